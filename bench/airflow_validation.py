"""Validation figures of the computed airflow (``airflow = "cfd"``, docs/world_sim.md).

1. Mass conservation: the largest discrete divergence |div u| dx / U0 over the recorded field
   S flow (the projection makes it round-off), and the volume balance inlet vs outlet.
2. The free jet: field M's fan with no sweep (``fan_scope_m_deg = 0``), time-averaged over the
   record; along its axis the centre-line speed Uc(x) and the half-width at half maximum b(x),
   fitted against the classical plane-jet laws, b = S (x - x0) with S about 0.10 and
   Uc / U0 = K (x / h)^(-1/2) with K about 2.4 (h = the slot width 2 b0).
3. Grid convergence: the same jet (and field S's mean speed at the source and the start points)
   at two cell sizes.
4. Run-time cost: ``CfdWind.velocity`` vs the kinematic ``WindField.velocity`` at 300 puffs.

    .venv/bin/python bench/airflow_validation.py            # about a minute of CPU (cached: less)
    .venv/bin/python bench/airflow_validation.py --cells 0.2 0.1 0.05   # a finer third grid
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np

from services.world_sim import airflow_cache
from services.world_sim.airflow_cfd import FlowSpec, Solver, flow_spec
from services.world_sim.cfd_wind import build_cfd_wind
from services.world_sim.layout import layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.wind import build_wind


def _spec(field: str, **world: float | str) -> tuple[FlowSpec, WorldParams]:
    p = WorldParams.from_params({"airflow": "cfd", **world})
    return flow_spec(field, layout_for_field(field), p), p


def _centres(frames: np.ndarray, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Time-mean u and v at cell centres."""
    u = frames[:, 0, :, :ny].astype(np.float64).mean(axis=0)
    v = frames[:, 1, :nx, :].astype(np.float64).mean(axis=0)
    return 0.5 * (u[1:] + u[:-1]), 0.5 * (v[:, 1:] + v[:, :-1])


def divergence() -> None:
    spec, p = _spec("S")
    solver = Solver(spec)
    worst = 0.0
    balance = 0.0
    steps = (spec.spin_up_frames + spec.record_frames) * spec.steps_per_frame
    for n in range(steps):
        solver.step()
        if n % 10 == 0:
            worst = max(worst, float(np.abs(solver.divergence()).max()))
            q_in = float(solver.u[0].sum()) * spec.cell_m
            q_out = float(solver.u[-1].sum()) * spec.cell_m
            balance = max(balance, abs(q_in - q_out) / max(q_in, 1e-12))
    print(
        f"1. mass: field S, {spec.shape[0]} x {spec.shape[1]} cells of {spec.cell_m} m, "
        f"{steps} steps: max |div u| dx / U0 = {worst * spec.cell_m / p.fan_speed_m_s:.1e}, "
        f"inlet vs outlet volume flux {balance:.1e}"
    )


def jet(cell_m: float) -> dict[str, float]:
    """The free jet's centre-line decay and spreading at one resolution."""
    spec, p = _spec("M", fan_scope_m_deg=0.0, cfd_cell_m=cell_m)
    frames = airflow_cache.frames(spec)
    nx, ny = spec.shape
    uc, _ = _centres(frames, nx, ny)
    dx = spec.cell_m
    xs = (np.arange(nx) + 0.5) * dx
    ys = (np.arange(ny) + 0.5) * dx
    h = 2.0 * p.fan_head_radius_m
    sel = (xs >= 1.0) & (xs <= 4.0)
    centre = []
    width = []
    for i in np.flatnonzero(sel):
        prof = uc[i]
        j = int(np.argmax(prof))
        top = float(prof[j])
        centre.append(top)
        # half-width at half maximum: interpolate where the profile falls to top / 2 each side
        half = top / 2.0
        lo, hi = j, j
        while lo > 0 and prof[lo] > half:
            lo -= 1
        while hi < ny - 1 and prof[hi] > half:
            hi += 1
        y_lo = np.interp(half, [prof[lo], prof[lo + 1]], [ys[lo], ys[lo + 1]])
        y_hi = np.interp(half, [prof[hi], prof[hi - 1]], [ys[hi], ys[hi - 1]])
        width.append(0.5 * (y_hi - y_lo))
    x = xs[sel]
    uc_line = np.array(centre)
    b = np.array(width)
    slope_b, icpt_b = np.polyfit(x, b, 1)
    exp_u, _ = np.polyfit(np.log(x / h), np.log(uc_line / p.fan_speed_m_s), 1)
    k_fit = float(np.mean(uc_line / p.fan_speed_m_s * np.sqrt(x / h)))
    at = {d: float(np.interp(d, x, uc_line)) for d in (1.0, 2.0, 3.0, 4.0)}
    bw = {d: float(np.interp(d, x, b)) for d in (2.0, 3.0)}
    return {
        "S": float(slope_b),
        "x0": float(-icpt_b / slope_b) if slope_b else math.nan,
        "exp": float(exp_u),
        "K": k_fit,
        **{f"uc{d:g}": v for d, v in at.items()},
        **{f"b{d:g}": v for d, v in bw.items()},
    }


def field_speeds(cell_m: float) -> dict[str, float]:
    """Field S: time-mean speed at the source and the start points' centre."""
    spec, _ = _spec("S", cfd_cell_m=cell_m)
    frames = airflow_cache.frames(spec)
    nx, ny = spec.shape
    u = frames[:, 0, :, :ny].astype(np.float64)
    v = frames[:, 1, :nx, :].astype(np.float64)
    uc = 0.5 * (u[:, 1:] + u[:, :-1])
    vc = 0.5 * (v[:, :, 1:] + v[:, :, :-1])
    speed = np.hypot(uc, vc).mean(axis=0)
    dx = spec.cell_m

    def at(x: float, y: float) -> float:
        return float(speed[min(nx - 1, int(x / dx)), min(ny - 1, int(y / dx))])

    return {"src": at(1.0, 2.5), "start": at(6.0, 2.5), "room": float(speed.mean())}


def run_cost() -> None:
    rng = np.random.default_rng(1)
    z = rng.uniform(0.1, 6.9, 300) + 1j * rng.uniform(0.1, 4.9, 300)
    p = WorldParams.from_params({"airflow": "cfd"})
    lay = layout_for_field("S")
    winds = {
        "cfd": build_cfd_wind("S", lay, p, np.random.default_rng(2)),
        "kinematic": build_wind("S", lay, p, np.random.default_rng(2)),
    }
    for name, w in winds.items():
        w.velocity(z)
        best = math.inf
        for _ in range(7):
            t0 = time.process_time()
            for _ in range(200):
                w.velocity(z, 0.05)
                w.advance()
            best = min(best, (time.process_time() - t0) / 200)
        print(f"4. run cost: {name:9s} velocity at 300 puffs {best * 1e6:6.1f} us/step")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=float, nargs="+", default=[0.2, 0.1])
    ap.add_argument("--skip-divergence", action="store_true")
    args = ap.parse_args()
    if not args.skip_divergence:
        divergence()
    results = {}
    for cell in args.cells:
        t0 = time.process_time()
        results[cell] = (jet(cell), field_speeds(cell))
        cpu = time.process_time() - t0
        r = results[cell][0]
        print(
            f"2. jet at {cell} m cells: b = {r['S']:.3f} (x - x0), x0 = {r['x0']:.2f} m; "
            f"Uc ~ x^{r['exp']:.2f}, Uc/U0 sqrt(x/h) = {r['K']:.2f}; "
            f"Uc at 1/2/3/4 m = {r['uc1']:.2f} / {r['uc2']:.2f} / {r['uc3']:.2f} / {r['uc4']:.2f}"
            f" m/s; b at 2/3 m = {r['b2']:.2f} / {r['b3']:.2f} m  (CPU {cpu:.1f} s incl. solves)"
        )
    print("   plane-jet laws: b = 0.10 (x - x0), Uc ~ x^-0.50, Uc/U0 sqrt(x/h) = 2.4")
    cells = sorted(results, reverse=True)
    for coarse, fine in itertools.pairwise(cells):
        jc, sc = results[coarse]
        jf, sf = results[fine]
        rel = {
            k: abs(jc[k] - jf[k]) / abs(jf[k])
            for k in ("uc1", "uc2", "uc3", "uc4", "b2", "b3", "S")
        }
        rels = {k: abs(sc[k] - sf[k]) / abs(sf[k]) for k in sc}
        print(
            f"3. grid {coarse} -> {fine} m: jet Uc at 1/2/3/4 m "
            f"{rel['uc1']:.0%} / {rel['uc2']:.0%} / {rel['uc3']:.0%} / {rel['uc4']:.0%}, "
            f"b at 2/3 m {rel['b2']:.0%} / {rel['b3']:.0%}, spreading rate {rel['S']:.0%}; "
            f"field S mean speed at source / start / room {sf['src']:.2f} / {sf['start']:.2f} / "
            f"{sf['room']:.2f} m/s, differ by {rels['src']:.0%} / {rels['start']:.0%} / "
            f"{rels['room']:.0%}"
        )
    run_cost()


if __name__ == "__main__":
    main()
