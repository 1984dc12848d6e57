"""The bus's per-cycle messages built as models and encoded, against the compiled encoder's path.

    .venv/bin/python bench/codec_paths.py [--robots 4,16,256] [--rounds 5]

For a world of each size (field M, stepped a few cycles so that the plume and the camera have
something to say), one process, the two paths alternating in each round:

- the observation batch: ``encode(Sensed.batch(...))`` (``model_construct`` per pose and reading,
  then ``model_dump`` and msgpack) against ``Sensed.batch_bytes(...)`` (protocol/fast.py's wire
  Structs, one compiled encode);
- the truth frame: ``encode(World.truth)`` built from the cycle's values, against
  ``World.truth_bytes()``.

Each path's bytes must equal the other's (checked). Prints microseconds per message, the
minimum over rounds of the mean of a block (the least disturbed figure on a shared machine).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from protocol import encode
from protocol.messages import Command, RunRequest
from services.world_sim.sensed import Sensed
from services.world_sim.world import World, _TruthValues


def per_call_us(fn: Callable[[], object], number: int) -> float:
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number * 1e6


def paths(
    sensed: Sensed, robots: set[int], values: _TruthValues
) -> dict[str, tuple[Callable[[], bytes], Callable[[], bytes]]]:
    """Per message: (built as models and encoded, built as wire Structs)."""
    return {
        "observations": (lambda: encode(sensed.batch(robots)), lambda: sensed.batch_bytes(robots)),
        "truth frame": (lambda: encode(values.frame()), values.frame_bytes),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", default="4,16,256")
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args()
    print(f"{'robots':>6}  {'message':<15} {'models us':>10} {'wire us':>9} {'ratio':>6}  bytes")
    for n in (int(x) for x in args.robots.split(",")):
        w = World(RunRequest(run="bench-1", field="M", method="bus", seed=1, n_robots=n))
        sensed = w.reset_sensed()
        for _ in range(5):
            sensed = w.step_observed(
                {
                    r: Command(run="bench-1", robot=r, k=w.k, v_m_s=0.1, omega_rad_s=0.1)
                    for r in w.awaiting
                }
            )
        values = w._truth_of  # the cycle's truth values: each path builds its frame from them
        assert values is not None
        pairs = paths(sensed, set(sensed.robots), values)
        number = max(20, 4000 // n)
        for name, (models, wire) in pairs.items():
            if models() != wire():
                raise SystemExit(f"{name}: the two paths' bytes differ at {n} robots")
            best_m = best_w = float("inf")
            for _ in range(args.rounds):
                best_m = min(best_m, per_call_us(models, number))
                best_w = min(best_w, per_call_us(wire, number))
            print(
                f"{n:>6}  {name:<15} {best_m:>10.1f} {best_w:>9.1f} {best_m / best_w:>5.1f}x"
                f"  {len(wire())}"
            )


if __name__ == "__main__":
    main()
