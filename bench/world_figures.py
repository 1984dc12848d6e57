"""Figures of the three wind fields (docs/figures/world_{M,S,N}.png) and their numbers.

For each field: a concentration snapshot after the spin-up (log colour scale, with the wind
vectors, source, start and end points) and, along the centre line downwind of the source, the
intermittency (fraction of 0.5 s samples whose true concentration exceeds 1 ppm and 10 ppm) and
the mean concentration over ``--seconds`` of simulated time. It also prints, per field, the plume
sweep at 3 m downwind: the std over time of the crosswind centroid of the concentration, and
the centroid's dominant period (peak of its spectrum: the garden hose swings at the fan period).
Wind statistics where the plume is (grid points with a true concentration above 1 ppm, every
2 s): speed percentiles, the share within the paper's 0.3-2.0 m/s, and, inside a jet (angular
profile above one half), the angle between upwind and the bearing to the inlet.

    .venv/bin/python bench/world_figures.py            # writes docs/figures/world_*.png
    .venv/bin/python bench/world_figures.py --seconds 120 --no-plots
    .venv/bin/python bench/world_figures.py --no-plots --set airflow=cfd   # the computed air
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.messages import ParamValue, RunRequest
from services.experiments.overrides import parse_value
from services.world_sim.wind import WindField
from services.world_sim.world import World

OUT = Path(__file__).resolve().parent.parent / "docs" / "figures"
THRESHOLDS_PPM = (1.0, 10.0)


def centre_line(world: World) -> tuple[np.ndarray, np.ndarray, str]:
    """Points downwind of the source along the field's mean flow, distance from the source."""
    sx, sy = world.layout.source
    if world.request.field in ("M", "S"):
        d = np.arange(0.25, world.layout.x_m - sx - 0.1, 0.25)
        return sx + d + 1j * sy, d, "x"
    d = np.arange(0.25, world.layout.y_m - sy - 0.1, 0.25)
    return sx + 1j * (sy + d), d, "y"


def cross_line(world: World, dist_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A crosswind transect ``dist_m`` downwind of the source and the crosswind coordinate."""
    sx, sy = world.layout.source
    if world.request.field in ("M", "S"):
        c = np.linspace(0.05, world.layout.y_m - 0.05, 60)
        return (sx + dist_m) + 1j * c, c
    c = np.linspace(0.05, world.layout.x_m - 0.05, 80)
    return c + 1j * (sy + dist_m), c


@dataclass
class Measured:
    world: World
    snapshot: tuple[np.ndarray, np.ndarray, np.ndarray]  # xs, ys, c (ppm)
    quiver: tuple[np.ndarray, np.ndarray, np.ndarray]  # x, y, wind (complex)
    dist: np.ndarray  # m downwind of the source
    mean: np.ndarray  # ppm
    intermittency: dict[float, np.ndarray]
    sweep_m: float
    period_s: float  # dominant period of the crosswind centroid at 3 m
    speeds: np.ndarray  # m/s where c > 1 ppm
    upwind_err_deg: np.ndarray  # upwind vs bearing to the inlet, in a jet, where c > 1 ppm
    puffs: int


def measure(
    field: str, seconds: float, seed: int, world: dict[str, ParamValue] | None = None
) -> Measured:
    w = World(
        RunRequest(
            run=f"fig{field}", field=field, method="stay", n_robots=4, seed=seed, world=world or {}
        )
    )
    w.reset()
    snap_xs = np.linspace(0.0, w.layout.x_m, 141)
    snap_ys = np.linspace(0.0, w.layout.y_m, 101)
    snapshot = w.plume.concentration_grid(snap_xs, snap_ys)
    qx, qy = np.meshgrid(np.linspace(0.35, 6.65, 10), np.linspace(0.35, 4.65, 7))
    quiver = (qx, qy, w.wind.velocity((qx + 1j * qy).ravel()).reshape(qx.shape))
    line, dist, _ = centre_line(w)
    cross, coord = cross_line(w, 3.0)
    samples, centroids = [], []
    gx, gy = np.meshgrid(np.linspace(0.3, 6.7, 33), np.linspace(0.3, 4.7, 23))
    grid = (gx + 1j * gy).ravel()
    speeds, errs = [], []
    p = w.params
    for k in range(round(seconds / p.cycle_s)):
        if k % 4 == 0:
            at = grid[w.plume.concentration(grid) > 1.0]
            u = w.wind.velocity(at)
            speeds.append(np.abs(u))
            err = np.full(len(at), np.inf)
            for jet in w.layout.jets:
                inlet = complex(*jet.at)
                err = np.minimum(err, np.degrees(np.abs(np.angle(-u * np.conj(inlet - at)))))
            # The computed flow (airflow = "cfd") has no jet profile: every plume point counts.
            wind = w.wind
            errs.append(err[wind.jet_profile(at) > 0.5] if isinstance(wind, WindField) else err)
        for _ in range(p.substeps):
            w.plume.step()
            w.wind.advance()
        samples.append(w.plume.concentration(line))
        prof = w.plume.concentration(cross)
        if prof.sum() > 1e-3:
            centroids.append(float((prof * coord).sum() / prof.sum()))
        else:
            centroids.append(centroids[-1] if centroids else float(coord.mean()))
    c = np.array(samples)
    cen = np.asarray(centroids) - np.mean(centroids)
    power = np.abs(np.fft.rfft(cen)) ** 2
    freq = np.fft.rfftfreq(len(cen), p.cycle_s)
    peak = int(np.argmax(power[1:])) + 1
    return Measured(
        world=w,
        snapshot=(snap_xs, snap_ys, snapshot),
        quiver=quiver,
        dist=dist,
        mean=c.mean(axis=0),
        intermittency={th: (c > th).mean(axis=0) for th in THRESHOLDS_PPM},
        sweep_m=float(np.std(centroids)) if centroids else math.nan,
        period_s=float(1.0 / freq[peak]),
        speeds=np.concatenate(speeds),
        upwind_err_deg=np.concatenate(errs),
        puffs=w.plume.n,
    )


def plot(field: str, m: Measured) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    w = m.world
    xs, ys, snap = m.snapshot
    qx, qy, qv = m.quiver
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.35, 1]})
    im = a.pcolormesh(
        xs, ys, np.maximum(snap, 1e-2), norm=LogNorm(1e-1, 1e3), cmap="magma", shading="auto"
    )
    fig.colorbar(im, ax=a, label="concentration (ppm)")
    a.quiver(qx, qy, qv.real, qv.imag, color="c", scale=12, width=0.004)
    sx, sy = w.layout.source
    a.plot(sx, sy, "w*", ms=14, label="source")
    for jet in w.layout.jets:
        a.plot(*jet.at, "cs", ms=9)
    a.plot(
        [r.start.x for r in w.started.robots],
        [r.start.y for r in w.started.robots],
        "go",
        label="start",
    )
    a.plot(
        [r.end.x for r in w.started.robots], [r.end.y for r in w.started.robots], "bs", label="end"
    )
    a.set_xlim(0, w.layout.x_m)
    a.set_ylim(0, w.layout.y_m)
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_title(f"field {field}: concentration after {w.params.spin_up_s:.0f} s spin-up")
    a.legend(loc="upper right", fontsize=7)
    for th, v in m.intermittency.items():
        b.plot(m.dist, v, label=f"P(c > {th:g} ppm)")
    b.set_ylim(0, 1)
    b.set_xlabel("distance downwind of the source along the centre line (m)")
    b.set_ylabel("intermittency")
    b2 = b.twinx()
    b2.semilogy(m.dist, m.mean, "k--", label="mean c")
    b2.set_ylabel("mean concentration (ppm), dashed")
    b.legend(loc="upper right", fontsize=8)
    b.set_title(f"centre line, sweep at 3 m: {m.sweep_m:.2f} m (std of centroid)")
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"world_{field}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    world = {k: parse_value(v) for k, _, v in (s.partition("=") for s in args.sets)}
    print(
        f"{'field':5} {'puffs':>5} {'sweep@3m':>9}  intermittency P(c>1ppm) at 1/3/5 m  mean ppm 1/3/5 m"
    )
    for field in "MSN":
        m = measure(field, args.seconds, args.seed, world)
        idx = [int(np.argmin(np.abs(m.dist - d))) for d in (1.0, 3.0, 5.0) if d <= m.dist.max()]
        inter, mean = m.intermittency[1.0], m.mean
        print(
            f"{field:5} {m.puffs:>5} {m.sweep_m:>8.2f}m  "
            + " ".join(f"{inter[i]:.2f}" for i in idx)
            + "   "
            + " ".join(f"{mean[i]:.1f}" for i in idx)
        )
        sp, er = m.speeds, m.upwind_err_deg
        print(
            f"      centroid period {m.period_s:.1f} s; wind where c > 1 ppm: speed p5/25/50/75/95 "
            + "/".join(f"{v:.2f}" for v in np.percentile(sp, [5, 25, 50, 75, 95]))
            + f" m/s, {((sp >= 0.3) & (sp <= 2.0)).mean():.0%} in 0.3-2.0; in a jet "
            + f"({len(er) / len(sp):.0%}) upwind vs bearing to the inlet p50/p90 "
            + f"{np.percentile(er, 50):.1f}/{np.percentile(er, 90):.1f} deg"
        )
        if not args.no_plots:
            print("  wrote", plot(field, m))


if __name__ == "__main__":
    main()
