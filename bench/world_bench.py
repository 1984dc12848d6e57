"""Benchmark of the world simulator, with pompy 0.1.1 stepping the same number of puffs beside it.

Prints:
1. the physics step cost of our world in field M at the spin-up's puff count: wind + plume + the
   concentration at 4 robots' sensors, per physics step (dt = 0.05 s), and the same work done by
   pompy 0.1.1 (WindModel.update + PlumeModel.update + ConcentrationValueCalculator at 4 points)
   with as many puffs, and the ratio;
2. simulated seconds per wall second of whole World runs (``World.step``: physics sub-steps,
   sensors, camera, collisions and the Observation/TruthFrame messages) at 4, 16, 64, 256 robots,
   and the wall time of a 600 s run with 4 robots.

pompy 0.1.1 calls ``float()`` on the 2-D array a scipy spline returns, which current numpy refuses;
the benchmark patches that one method at run time (``_patch_pompy``), it does not vendor pompy.

    .venv/bin/python bench/world_bench.py            # about half a minute on one core
    .venv/bin/python bench/world_bench.py --quick
"""

from __future__ import annotations

import argparse
import math
import time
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


def _best(block: Any, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls of ``block`` (the machine is shared: the minimum
    is the figure least disturbed by other processes; both sides are measured the same way)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        block()
        best = min(best, time.perf_counter() - t0)
    return best


def ours_step_cost(cycles: int, repeats: int) -> tuple[float, float]:
    """(seconds per physics step, mean puffs) of wind + plume + 4 gas sensors' lag.

    Runs the world's own physics path (``World._physics``: the sensors' concentrations of a
    cycle's steps are computed in one batch at its end), robots standing at their start points.
    """
    w = World(RunRequest(run="bench", field="M", method="stay", n_robots=4, seed=1))
    w.reset()
    steps = w.params.substeps
    n_puffs: list[int] = []

    def block() -> None:
        for _ in range(cycles):
            w._physics(steps, move=False)
            n_puffs.append(w.plume.n)

    return _best(block, repeats) / (cycles * steps), float(np.mean(n_puffs))


def pompy_step_cost(n_puffs: int, steps: int, repeats: int) -> tuple[float, float]:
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

    def block() -> None:
        # Puffs spread over the plume's area (pompy starts them all at the source), topped up to
        # the count before each block, so every block steps as many puffs as ours.
        missing = n_puffs - len(plume.puffs)
        for _ in range(max(missing, 0)):
            plume.puffs.append(pm.Puff(rng.uniform(1.0, 6.5), rng.uniform(1.5, 3.5), 0.0, 0.01))
        for _ in range(steps):
            wind.update(0.05)
            plume.update(0.05)
            conc.calc_conc_list(plume.puff_array, xs, ys, 0.0)
            counts.append(len(plume.puffs))

    return _best(block, repeats) / steps, float(np.mean(counts))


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
    ours_dt, ours_puffs = ours_step_cost(100, repeats)
    pompy_dt, pompy_puffs = pompy_step_cost(round(ours_puffs), 20, repeats)
    print("physics step (dt 0.05 s): wind + plume + concentration at 4 sensors, field M")
    print(f"  (best of {repeats} blocks each: 1000 steps ours, 20 steps pompy)")
    print(f"  ours   {ours_dt * 1e6:9.1f} us/step  at {ours_puffs:6.0f} puffs (spin-up count)")
    print(f"  pompy  {pompy_dt * 1e6:9.1f} us/step  at {pompy_puffs:6.0f} puffs (0.1.1, patched)")
    print(f"  ratio  ours / pompy step rate = {pompy_dt / ours_dt:.0f}x")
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
