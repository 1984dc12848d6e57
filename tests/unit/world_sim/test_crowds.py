"""Study crowds (8 and 16 robots) finish: every robot reaches its own end point (SPEC 3, Home).

In-process runs (World + one Agent per robot, services.tracker.inproc) with method bus and the
default 600 s time limit: the run must end "all_home", never "timeout" with robots boxed in.
"""

from __future__ import annotations

import pytest

from protocol.messages import RunRequest
from services.tracker.inproc import run


@pytest.mark.parametrize("field", ["M", "N"])
@pytest.mark.parametrize("n", [8, 16])
def test_crowds_of_the_study_all_get_home(field: str, n: int) -> None:
    req = RunRequest(run=f"crowd-{field}-{n}", field=field, method="bus", n_robots=n, seed=1)
    result = run(req)
    assert result.ended.reason == "all_home", result.ended
    assert result.ended.k * 0.5 < req.time_limit_s
