"""The referee: tells each robot when it has found the source (design §3.3, "Home").

No real robot knows where the source stands; in the paper's lab the experimenter, watching the
overhead camera, calls a robot that reached it. So the robots are not told the source (what they
receive, ``RunStarted.briefing()``, leaves it out), and the world's referee judges instead: a
robot is at the source while its tracked pose lies within ``source_radius_m`` of it
(``Observation.at_source``).

The tracked pose is the camera fix of the cycle or, when the camera missed the robot, the previous
tracked pose dead-reckoned with the command the robot held (services/kinematics.py) -- the very
pose the robot estimates of itself (services/robot_agent/perception.py). So the referee's call is
the robot's own former test, bit for bit, and the study's results do not move. Pure: the world
calls ``commanded`` with each command it applies and ``judge`` once per robot and cycle.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from protocol.messages import RobotPose
from services.kinematics import Pose, dead_reckon


class SourceReferee:
    def __init__(
        self,
        source: tuple[float, float],
        radius_m: float,
        starts: Iterable[tuple[int, tuple[float, float]]],
        cycle_s: float,
    ) -> None:
        """``starts``: (robot, start point); a robot's pose before its first fix is its start
        point, heading 0, as the robot's own estimate begins."""
        self.source = source
        self.radius_m = radius_m
        self.cycle_s = cycle_s
        self._start = {r: (x, y, 0.0) for r, (x, y) in starts}
        self._pose: dict[int, Pose] = {}
        self._held: dict[int, tuple[float, float]] = {}  # (v, omega) of the last command

    def commanded(self, robot: int, v_m_s: float, omega_rad_s: float) -> None:
        """The command robot ``robot`` holds from now on (as sent, before the world clips it)."""
        self._held[robot] = (v_m_s, omega_rad_s)

    def judge(self, robot: int, fix: RobotPose | None) -> bool:
        """This cycle's call for ``robot`` from the camera's ``fix`` (None: missed)."""
        if fix is not None:
            pose: Pose = (fix.x, fix.y, fix.theta)
        else:
            prev = self._pose.get(robot, self._start[robot])
            v, omega = self._held.get(robot, (0.0, 0.0))
            pose = dead_reckon(prev, v, omega, self.cycle_s)
        self._pose[robot] = pose
        return math.hypot(pose[0] - self.source[0], pose[1] - self.source[1]) <= self.radius_m

    def forget(self, robot: int) -> None:
        """The robot left the run."""
        self._pose.pop(robot, None)
        self._held.pop(robot, None)
