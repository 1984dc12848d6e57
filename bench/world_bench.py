"""Benchmark of the world simulator, with pompy 0.1.1 stepping the same number of puffs beside it.

Prints:
1. the physics step cost of our world in field M at the spin-up's puff count (and topped up to
   500 and 1180 puffs): wind + plume + the concentration at 4 robots' sensors, per physics step
   (dt = 0.05 s), and the same work done by pompy 0.1.1 (WindModel.update + PlumeModel.update +
   ConcentrationValueCalculator at 4 points) with as many puffs, and the ratio; the two sides'
   blocks alternate and are timed in CPU time (the machine is shared);
2. simulated seconds per wall second of whole World runs (``World.step``: physics sub-steps,
   sensors, camera, collisions and the Observation/TruthFrame messages) at 4, 16, 64, 256 robots,
   and the wall time of a 600 s run with 4 robots.

pompy 0.1.1 calls ``float()`` on the 2-D array a scipy spline returns, which current numpy refuses;
the benchmark patches that one method at run time (``_patch_pompy``), it does not vendor pompy.

    .venv/bin/python bench/world_bench.py            # about a minute on one core
    .venv/bin/python bench/world_bench.py --quick
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from protocol.messages import Command, RunRequest
from services.world_sim.world import World


def _patch_pompy() -> Any:
    """Import pompy and make WindModel.velocity_at_pos work with current numpy/scipy."""
    import pompy.models as pm

    def velocity_at_pos(self: Any, x: float, y: float) -> np.ndarray:
        if not self._interp_set:
            self._set_interpolators()
        # .ev returns a 0-d array for scalar input; the original float()s a (1, 1) array.
        return np.array([float(self._interp_u.ev(x, y)), float(self._interp_v.ev(x, y))])

    pm.WindModel.velocity_at_pos = velocity_at_pos
    return pm


Block = tuple[Callable[[], None], Callable[[], None]]  # (prepare, untimed; run, timed)


def _interleaved(blocks: dict[str, Block], repeats: int) -> dict[str, float]:
    """Smallest CPU time (this process) of ``repeats`` runs of each block, the blocks taking
    turns: on a shared machine both sides then see the same load, and CPU time leaves out the
    other processes' turns (the minimum is the figure least disturbed by them). Each run is
    preceded by its block's untimed ``prepare``."""
    best = dict.fromkeys(blocks, math.inf)
    for _ in range(repeats):
        for name, (prepare, run) in blocks.items():
            prepare()
            t0 = time.process_time()
            run()
            best[name] = min(best[name], time.process_time() - t0)
    return best


def ours_block(cycles: int, target_puffs: int = 0) -> tuple[Block, list[int]]:
    """A block of ``cycles`` control cycles of wind + plume + 4 gas sensors' lag, and the puff
    counts it saw.

    Runs the world's own physics path (``World._physics``: the sensors' concentrations of a
    cycle's steps are computed in one batch at its end), robots standing at their start points.
    Every run starts from the same state (a new world just after its spin-up, made in the
    untimed ``prepare``), so every run steps the same puffs: the plume's own count wanders between
    about 200 and 290 from one 50 s stretch to the next. ``target_puffs`` tops the plume up to
    that count every cycle with puffs spread over the plume's area (as the pompy side does), for
    the comparison at larger counts.
    """
    n_puffs: list[int] = []
    state: dict[str, Any] = {}

    def prepare() -> None:
        w = World(RunRequest(run="bench", field="M", method="stay", n_robots=4, seed=1))
        w.reset()
        state["w"], state["rng"] = w, np.random.default_rng(1)
        n_puffs.clear()

    def run() -> None:
        w, rng = state["w"], state["rng"]
        steps = w.params.substeps
        for _ in range(cycles):
            missing = target_puffs - w.plume.n
            if missing > 0:  # topped up every cycle (timed: it counts against ours)
                z = rng.uniform(1.0, 6.5, missing) + 1j * rng.uniform(1.5, 3.5, missing)
                w.plume.add_puffs(z, np.full(missing, 0.01**2))
            w._physics(steps, move=False)
            n_puffs.append(w.plume.n)

    return (prepare, run), n_puffs


def pompy_block(n_puffs: int, steps: int) -> tuple[Block, list[int]]:
    pm = _patch_pompy()
    from pompy.processors import ConcentrationValueCalculator

    region = pm.Rectangle(0.0, 7.0, 0.0, 5.0)
    rng = np.random.RandomState(1)
    # Diffusivity and noise scaled down to the room: pompy's defaults (k = 20 m^2/s on a 0.35 m
    # grid) make its explicit scheme unstable at dt = 0.05 s.
    wind = pm.WindModel(
        region, 21, 21, u_av=0.8, v_av=0.0, k_x=0.2, k_y=0.2, noise_gain=0.3, rng=rng
    )
    plume = pm.PlumeModel(
        region,
        (1.0, 2.5, 0.0),
        wind,
        model_z_disp=False,
        centre_rel_diff_scale=0.1,
        puff_init_rad=0.02,
        puff_spread_rate=3e-3,
        puff_release_rate=20.0,
        init_num_puffs=0,
        max_num_puffs=100_000,
        rng=rng,
    )
    conc = ConcentrationValueCalculator(0.1)
    xs, ys = np.array([6.0, 6.0, 6.0, 6.0]), np.array([1.6, 2.2, 2.8, 3.4])
    counts: list[int] = []

    def run() -> None:
        # Puffs spread over the plume's area (pompy starts them all at the source), topped up to
        # the count before every step, so that every step moves as many puffs as ours (its wind
        # carries a few a step out of its region).
        for _ in range(steps):
            missing = n_puffs - len(plume.puffs)
            for _ in range(max(missing, 0)):
                plume.puffs.append(pm.Puff(rng.uniform(1.0, 6.5), rng.uniform(1.5, 3.5), 0.0, 0.01))
            wind.update(0.05)
            plume.update(0.05)
            conc.calc_conc_list(plume.puff_array, xs, ys, 0.0)
            counts.append(len(plume.puffs))

    def prepare() -> None:
        counts.clear()

    return (prepare, run), counts


def compare(repeats: int, target_puffs: int = 0) -> tuple[float, float, float, float]:
    """(ours s/step, ours mean puffs, pompy s/step, pompy mean puffs), blocks interleaved.

    ``target_puffs`` 0: the plume's own count after the spin-up; else topped up to that count."""
    cycles, pompy_steps = 100, 20
    ours, ours_n = ours_block(cycles, target_puffs)
    ours[0]()
    ours[1]()  # an untimed run: the puff count pompy is given (every run has the same)
    pompy, pompy_n = pompy_block(round(float(np.mean(ours_n))), pompy_steps)
    best = _interleaved({"ours": ours, "pompy": pompy}, repeats)
    return (
        best["ours"] / (cycles * 10),
        float(np.mean(ours_n)),
        best["pompy"] / pompy_steps,
        float(np.mean(pompy_n)),
    )


def run_rate(n_robots: int, sim_s: float) -> tuple[float, float, float, int]:
    """(simulated s per wall s, wall s, CPU s, collisions) of a World run with fixed commands.

    CPU time (this process only) beside wall time: on a shared machine the wall time also
    counts the other processes' turns."""
    w = World(
        RunRequest(
            run="bench", field="M", method="stay", n_robots=n_robots, seed=2, time_limit_s=sim_s
        )
    )
    w.reset()
    collisions = 0
    t0, c0 = time.perf_counter(), time.process_time()
    while w.ended is None:
        k = w.k
        # Every robot shuttles 1 m back and forth along its heading at 0.05 m/s, weaving a
        # little: four robots 0.6 m apart never touch; lattice crowds (0.32 m) take the
        # contact-checked path every cycle.
        cmds = {
            r: Command(
                run="bench",
                robot=r,
                k=k,
                v_m_s=-0.05 if (k // 40) % 2 else 0.05,
                omega_rad_s=0.02 * math.sin(0.1 * k + r),
            )
            for r in w.awaiting
        }
        _, truth = w.step(cmds)
        collisions += len(truth.collisions)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sim_s / wall, wall, cpu, collisions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a rough figure)")
    args = ap.parse_args()
    repeats = 3 if args.quick else 7
    print("physics step (dt 0.05 s): wind + plume + concentration at 4 sensors, field M")
    print(
        f"  (best of {repeats} interleaved blocks each, CPU time of this process: 1000 steps ours,"
        " 20 steps pompy 0.1.1, patched)"
    )
    for target in (0, 500, 1180):
        ours_dt, ours_puffs, pompy_dt, pompy_puffs = compare(repeats, target)
        what = "spin-up count" if target == 0 else "topped up"
        print(
            f"  {ours_puffs:6.0f} puffs ({what + '):':15s} ours {ours_dt * 1e6:7.1f} us/step, pompy"
            f" {pompy_dt * 1e6:8.1f} us/step at {pompy_puffs:5.0f} puffs: ours / pompy step rate"
            f" = {pompy_dt / ours_dt:.1f}x"
        )
    print("whole World runs (10 sub-steps per 0.5 s cycle, messages included)")
    for n in (4, 16, 64, 256):
        sim_s = 600.0 if n == 4 else (120.0 if args.quick else 300.0) / (1 + n // 64)
        rate, wall, cpu, coll = run_rate(n, sim_s)
        print(
            f"  {n:4d} robots: {rate:8.0f} sim s / wall s   ({sim_s:.0f} s simulated in"
            f" {wall:.2f} s wall, {cpu:.2f} s CPU, {coll} contacts)"
        )


if __name__ == "__main__":
    main()
