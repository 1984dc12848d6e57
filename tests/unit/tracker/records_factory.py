"""Hand-built Track-Out records for the tracker's tests."""

from __future__ import annotations

import math

from protocol.base import Point
from protocol.messages import Method, TrackOutRecord

SOURCE = Point(x=1.0, y=2.5)


def trackout(
    *,
    run: str = "r0",
    robot: int = 0,
    index: int = 0,
    method: Method = "bus",
    outcome: str = "success",
    t_l: int = 6,
    start: tuple[float, float] = (3.0, 2.5),
    end: tuple[float, float] = (2.5, 2.5),
    branch: str = "fixed",
) -> TrackOutRecord:
    """A Track-Out from ``start`` to ``end`` with source distances measured to SOURCE."""
    d0 = math.hypot(start[0] - SOURCE.x, start[1] - SOURCE.y)
    d1 = math.hypot(end[0] - SOURCE.x, end[1] - SOURCE.y)
    return TrackOutRecord(
        run=run,
        robot=robot,
        index=index,
        method=method,
        k_start=10 * index,
        k_end=10 * index + t_l,
        outcome=outcome,  # type: ignore[arg-type]
        t_l=t_l,
        bias_rad=0.1,
        branch=branch,  # type: ignore[arg-type]
        start=Point(x=start[0], y=start[1]),
        end=Point(x=end[0], y=end[1]),
        source_dist_start_m=d0,
        source_dist_end_m=d1,
        psi_l_rad=0.0,
    )
