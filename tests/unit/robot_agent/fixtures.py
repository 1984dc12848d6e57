"""Hand-built runs and observations for the agent's unit tests (no world simulator needed)."""

from __future__ import annotations

from protocol.base import Point
from protocol.messages import (
    Method,
    Observation,
    RobotPose,
    RobotSetup,
    RunRequest,
    RunStarted,
)

SOURCE = (1.0, 2.5)


def setup(method: Method = "vtf", n_robots: int = 2, params: dict | None = None) -> RunStarted:
    req = RunRequest(run="t1", field="M", method=method, n_robots=n_robots, params=params or {})
    robots = [
        RobotSetup(robot=i, start=Point(x=6.0, y=1.0 + i), end=Point(x=6.5, y=0.5 + i))
        for i in range(n_robots)
    ]
    announced = RunStarted(
        run="t1", sim="sim0", request=req, source=Point(x=SOURCE[0], y=SOURCE[1]), robots=robots
    )
    return announced.briefing()  # what a robot is told: not the source


def obs(
    k: int,
    gas: float,
    x: float,
    y: float,
    theta: float = 3.14159,
    wind: tuple[float, float] = (0.6, 0.0),
    robot: int = 0,
    others: list[RobotPose] | None = None,
    seen: bool = True,
    at_source: bool = False,
) -> Observation:
    """An observation of robot ``robot``; ``wind`` is the relative reading (world frame);
    ``at_source``: the referee's call."""
    own = RobotPose(robot=robot, x=x, y=y, theta=theta) if seen else None
    return Observation(
        run="t1",
        robot=robot,
        k=k,
        t_s=0.5 * k,
        gas=gas,
        wind_rel_u=wind[0],
        wind_rel_v=wind[1],
        own=own,
        others=others or [],
        at_source=at_source,
    )
