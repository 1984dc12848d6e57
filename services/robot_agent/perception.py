"""What the robot knows of itself and the others in one cycle (design §3.1 to 3.3).

Own pose: the camera fix, or dead reckoning from the previous command when the camera missed a
frame. Wind: the absolute wind from the relative one and the robot's motion, averaged over the
last ``wind_samples`` cycles. Gas: the Eq. 8 detector. Other robots: their camera fixes, with a
velocity from successive fixes (for the potential field's relative velocity), predicted forward
over missed frames.

``peek`` is pure (the agent asks before the store is read what this cycle will do); ``commit``
applies the same percept once the cycle is stepped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.messages import Observation
from services.robot_agent.angles import wrap
from services.robot_agent.apf import Obstacle
from services.robot_agent.detection import Detector
from services.robot_agent.params import AgentParams
from services.robot_agent.wind_estimate import WindEstimate, absolute_wind, direction

_TRACK_HORIZON_CYCLES = 4  # predict another robot's position over at most this many missed frames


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


@dataclass(slots=True)
class _Track:
    x: float
    y: float
    vx: float
    vy: float
    k: int


class Perception:
    def __init__(self, robot: int, start: tuple[float, float], params: AgentParams) -> None:
        self.robot = robot
        self.start = start
        self.params = params
        self.detector = Detector(params.delta, params.detection_margin)
        self.wind = WindEstimate(params.wind_samples)
        self.pose: tuple[float, float, float] | None = None
        self.last_cmd = (0.0, 0.0)  # (v m/s, omega rad/s) held during the last cycle
        self.tracks: dict[int, _Track] = {}
        self.k_now = 0

    def peek(self, obs: Observation) -> Percept:
        """This cycle's percept, without changing any state."""
        v, omega = self.last_cmd
        dt = self.params.cycle_s
        prev = (self.start[0], self.start[1], 0.0) if self.pose is None else self.pose
        mid = prev[2] + omega * dt / 2.0
        if obs.own is not None:
            x, y, theta = obs.own.x, obs.own.y, obs.own.theta
        else:  # dead reckoning over a missed camera frame
            x = prev[0] + v * math.cos(mid) * dt
            y = prev[1] + v * math.sin(mid) * dt
            theta = wrap(prev[2] + omega * dt)
        u_abs, v_abs = absolute_wind(obs.wind_rel_u, obs.wind_rel_v, v, mid)
        mu, mv = self.wind.with_sample(u_abs, v_abs)
        detected = self.detector.peek(obs.gas)
        return Percept(x, y, theta, u_abs, v_abs, direction(mu, mv), detected, mu, mv)

    def commit(self, obs: Observation, p: Percept) -> None:
        self.pose = (p.x, p.y, p.theta)
        self.wind.add(p.u_abs, p.v_abs)
        self.detector.update(obs.gas)
        self._update_tracks(obs)

    def _update_tracks(self, obs: Observation) -> None:
        dt = self.params.cycle_s
        for pose in obs.others:
            if pose.robot == self.robot:
                continue
            old = self.tracks.get(pose.robot)
            if old is None or obs.k <= old.k:
                self.tracks[pose.robot] = _Track(pose.x, pose.y, 0.0, 0.0, obs.k)
                continue
            span = (obs.k - old.k) * dt
            # Half of each new difference: camera noise on one difference is ~4 cm/s per axis.
            vx = 0.5 * old.vx + 0.5 * (pose.x - old.x) / span
            vy = 0.5 * old.vy + 0.5 * (pose.y - old.y) / span
            self.tracks[pose.robot] = _Track(pose.x, pose.y, vx, vy, obs.k)
        self.k_now = obs.k

    def obstacles(self) -> list[Obstacle]:
        """The other robots, predicted to now over missed frames (potential field input)."""
        dt = self.params.cycle_s
        out = []
        for t in self.tracks.values():
            ahead = min(self.k_now - t.k, _TRACK_HORIZON_CYCLES) * dt
            out.append(
                Obstacle(
                    t.x + t.vx * ahead, t.y + t.vy * ahead, t.vx, t.vy, self.params.robot_radius_m
                )
            )
        return out
