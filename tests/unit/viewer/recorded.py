"""One short recorded run for the viewer's tests (in process: the same cores the services run)."""

from __future__ import annotations

from functools import cache

from protocol.messages import RobotTruth, RunRequest, TruthFrame
from services.experiments import inproc
from services.tracker.records import RunResult


@cache
def recorded_run() -> RunResult:
    res = inproc.run(RunRequest(run="view-a", field="S", method="vtf", seed=7, time_limit_s=90.0))
    assert res.trackouts, "the run should have Track-Outs to draw"
    return res


def truth_frames(res: RunResult) -> list[TruthFrame]:
    """Truth frames carrying the recorded paths (what the world published, headings aside)."""
    out = []
    for i, k in enumerate(res.trajectory.k):
        robots = [
            RobotTruth(
                robot=r,
                x=pts[i][0],
                y=pts[i][1],
                theta=0.0,
                conc=0.0,
                gas=0.0,
                wind_u=0.0,
                wind_v=0.0,
            )
            for r, pts in res.trajectory.xy.items()
        ]
        out.append(TruthFrame(run=res.run, k=k, t_s=k * 0.5, robots=robots))
    return out
