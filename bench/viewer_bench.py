"""What watching costs: the world's plume frame beside a cycle, and the viewer's fold of a cycle.

Prints, for a 4-robot run in each field (the robots driving about, the plume at its working puff
count):
1. the wall time of one ``World.step`` (a 0.5 s control cycle) and of one ``frame_of`` (the
   PlumeFrame the world publishes every 4 cycles), and the frame's share of the world's time at
   the default period;
2. the size of an encoded frame, and the viewer's cost to fold one cycle (truth update plus its
   JSON encoding, once whatever the number of watchers).

    .venv/bin/python bench/viewer_bench.py          # about ten seconds on one core
"""

from __future__ import annotations

import json
import time

from protocol import encode
from protocol.messages import Command, RunRequest
from services.viewer.scene import RunScene
from services.world_sim.plume_frame import DEFAULT_EVERY, FrameGrid, frame_of
from services.world_sim.world import World


def _best(fn, repeats: int = 5) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_field(field: str, grid: FrameGrid, cycles: int = 40) -> str:
    req = RunRequest(run="bench", field=field, method="bus", seed=1000)
    w = World(req)
    w.reset()
    scene = RunScene(w.started)

    def cycles_run() -> None:
        for _ in range(cycles):
            k = w.k
            w.step(
                {
                    r: Command(run="bench", robot=r, k=k, v_m_s=0.2, omega_rad_s=0.3 * (r - 1.5))
                    for r in w.awaiting
                }
            )

    cycle_s = _best(cycles_run, 3) / cycles
    frame_s = _best(lambda: frame_of("bench", w.k, w.t_s, w.plume, w.wind, grid), 20)
    size = len(encode(frame_of("bench", w.k, w.t_s, w.plume, w.wind, grid)))
    truth = w.truth
    assert truth is not None
    fold_s = _best(lambda: json.dumps(scene.on_truth(truth.model_copy(update={"k": w.k}))), 200)
    share = frame_s / DEFAULT_EVERY / cycle_s
    return (
        f"{field:>5} {cycle_s * 1e3:9.2f} {frame_s * 1e3:9.2f} {share:7.1%} {size:8d} "
        f"{fold_s * 1e6:8.1f}"
    )


def main() -> None:
    grid = FrameGrid()
    print(
        f"{'field':>5} {'cycle ms':>9} {'frame ms':>9} {'share':>7} {'frame B':>8} {'fold us':>8}"
    )
    for field in ("M", "S", "N"):
        print(bench_field(field, grid))


if __name__ == "__main__":
    main()
