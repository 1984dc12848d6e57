"""What the robot knows of itself and the others in one cycle (design §3.1 to 3.3).

Own pose: the camera fix, or dead reckoning from the previous command when the camera missed a
frame. Wind: the absolute wind from the relative one and the robot's motion, averaged over the
last ``wind_samples`` cycles. Gas: the Eq. 8 detector. Other robots: camera tracks
(services/robot_agent/tracks.py): their own, fed from the observation's others, or the agent
process's, shared by the robots it hosts and fed once per cycle from the frame.

``peek`` is pure (the agent asks before the store is read what this cycle will do); ``commit``
applies the same percept once the cycle is stepped.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.messages import Observation
from services.kinematics import dead_reckon
from services.robot_agent.apf import FieldConfig, Obstacle
from services.robot_agent.detection import Detector
from services.robot_agent.params import AgentParams
from services.robot_agent.tracks import Tracks
from services.robot_agent.wind_estimate import WindEstimate, absolute_wind, direction


@dataclass(frozen=True, slots=True)
class Percept:
    x: float
    y: float
    theta: float
    u_abs: float  # this cycle's absolute wind sample, m/s
    v_abs: float
    psi: float  # direction of the averaged absolute wind (downwind)
    detected: bool
    mean_u_m_s: float = 0.0  # the averaged absolute wind
    mean_v_m_s: float = 0.0
    at_source: bool = False  # the referee says it has found the source (Observation.at_source)


class Perception:
    def __init__(
        self,
        robot: int,
        start: tuple[float, float],
        params: AgentParams,
        tracks: Tracks | None = None,
    ) -> None:
        """``tracks``: the agent process's shared tracks (updated by it, not here), or None
        for this robot's own, fed from each observation's others."""
        self.robot = robot
        self.start = start
        self.params = params
        self.detector = Detector(params.delta, params.detection_margin)
        self.wind = WindEstimate(params.wind_samples)
        self.pose: tuple[float, float, float] | None = None
        self.last_cmd = (0.0, 0.0)  # (v m/s, omega rad/s) held during the last cycle
        self.shared = tracks is not None
        self.tracks = (
            tracks if tracks is not None else Tracks(params.cycle_s, params.robot_radius_m)
        )

    def peek(self, obs: Observation) -> Percept:
        """This cycle's percept, without changing any state."""
        v, omega = self.last_cmd
        dt = self.params.cycle_s
        prev = (self.start[0], self.start[1], 0.0) if self.pose is None else self.pose
        mid = prev[2] + omega * dt / 2.0
        if obs.own is not None:
            x, y, theta = obs.own.x, obs.own.y, obs.own.theta
        else:  # dead reckoning over a missed camera frame
            x, y, theta = dead_reckon(prev, v, omega, dt)
        u_abs, v_abs = absolute_wind(obs.wind_rel_u, obs.wind_rel_v, v, mid)
        mu, mv = self.wind.with_sample(u_abs, v_abs)
        detected = self.detector.peek(obs.gas)
        return Percept(
            x, y, theta, u_abs, v_abs, direction(mu, mv), detected, mu, mv, obs.at_source
        )

    def commit(self, obs: Observation, p: Percept) -> None:
        self.pose = (p.x, p.y, p.theta)
        self.wind.add(p.u_abs, p.v_abs)
        self.detector.update(obs.gas)
        self._update_tracks(obs)

    def _update_tracks(self, obs: Observation) -> None:
        if not self.shared:
            self.tracks.update(obs.k, obs.others, skip=self.robot)

    def obstacles(
        self, v_m_s: float | None = None, cfg: FieldConfig | None = None
    ) -> list[Obstacle]:
        """The other robots, predicted to now over missed frames (potential field input); given
        this robot's speed and the field, only those that can repel it (tracks.py)."""
        if v_m_s is None or cfg is None or self.pose is None:
            return self.tracks.obstacles(self.robot)
        return self.tracks.near(self.robot, self.pose[0], self.pose[1], v_m_s, cfg)
