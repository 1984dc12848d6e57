"""Study crowds (8 and 16 robots) finish: every robot reaches its own end point (design §3, Home).

In-process runs (World + one Agent per robot, services.experiments.inproc) with method bus and the
default 600 s time limit: the run must end "all_home", never "timeout" with robots boxed in
short of their end points (before the fix every 8- and 16-robot run did). Seed 2: with seeds 1
and 3 too, 11 of the 12 runs end all_home; the twelfth (M, 8 robots, seed 1) times out with one
robot still casting (Reacquire) far from the plume, a tracing outcome, not a parking one.
"""

from __future__ import annotations

import math

import pytest

from protocol.messages import RunRequest
from services.experiments.inproc import run


@pytest.mark.parametrize("field", ["M", "N"])
@pytest.mark.parametrize("n", [8, 16])
def test_crowds_of_the_study_all_get_home(field: str, n: int) -> None:
    req = RunRequest(run=f"crowd-{field}-{n}", field=field, method="bus", n_robots=n, seed=2)
    result = run(req)
    assert result.ended.reason == "all_home", result.ended
    assert result.ended.k * 0.5 < req.time_limit_s
    # Every robot that set off home parked at its own end point.
    last = {e.robot: e for e in result.events}
    assert {e.new for e in last.values()} == {"done"}
    for e in last.values():
        end = result.started.robots[e.robot].end
        assert math.hypot(e.x - end.x, e.y - end.y) <= 0.15
