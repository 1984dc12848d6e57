"""The other robots as an agent sees them: camera tracks, and the ones that can repel it.

A track is another robot's last camera fix with a velocity from successive fixes (half of each
new difference: camera noise on one difference is ~4 cm/s per axis), predicted forward over
missed frames (at most ``TRACK_HORIZON_CYCLES``). A track depends only on the camera's fixes of
that robot, so every robot of an agent process that steps every cycle holds the same tracks:
the batched cycle (services/robot_agent/service.py) keeps one ``Tracks`` per process and run,
updated once per cycle from the frame, instead of one copy per robot. A lone agent (the
per-robot messages, the in-process runner) keeps its own, fed from its observation's others.

``near`` gives a robot the obstacles of the potential field (services/robot_agent/apf.py), in
track order, leaving out only those that provably exert no force (farther than
``apf.reach_m``): the field's sum is the same, bit for bit, as over every track, and a robot in
a crowd of n costs its neighbours, not n.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from protocol.messages import RobotPose
from services.robot_agent.apf import FieldConfig, Obstacle, reach_m

TRACK_HORIZON_CYCLES = 4  # predict another robot's position over at most this many missed frames
# Below this many tracks every one is handed to the field (no filtering to pay for).
_FILTER_FROM = 16
# Slack on the reach (m): the filter's numpy arithmetic and the field's differ by rounding only
# (~1e-15 m); a micrometre more keeps every obstacle the field could feel.
_SLACK_M = 1e-6


@dataclass(slots=True)
class Track:
    x: float
    y: float
    vx: float
    vy: float
    k: int


class Tracks:
    def __init__(self, cycle_s: float, radius_m: float) -> None:
        self.cycle_s = cycle_s
        self.radius_m = radius_m  # every robot's body (the obstacles' radius)
        self.tracks: dict[int, Track] = {}
        self.k_now = 0
        self._arrays: tuple[np.ndarray, ...] | None = None  # predicted, for ``near``; per k

    def update(self, k: int, poses: Iterable[RobotPose], skip: int | None = None) -> None:
        """Cycle ``k``'s camera fixes (``skip``: the observer's own)."""
        dt = self.cycle_s
        for pose in poses:
            if pose.robot == skip:
                continue
            old = self.tracks.get(pose.robot)
            if old is None or k <= old.k:
                self.tracks[pose.robot] = Track(pose.x, pose.y, 0.0, 0.0, k)
                continue
            span = (k - old.k) * dt
            vx = 0.5 * old.vx + 0.5 * (pose.x - old.x) / span
            vy = 0.5 * old.vy + 0.5 * (pose.y - old.y) / span
            self.tracks[pose.robot] = Track(pose.x, pose.y, vx, vy, k)
        self.k_now = k
        self._arrays = None

    def _obstacle(self, t: Track) -> Obstacle:
        ahead = min(self.k_now - t.k, TRACK_HORIZON_CYCLES) * self.cycle_s
        return Obstacle(t.x + t.vx * ahead, t.y + t.vy * ahead, t.vx, t.vy, self.radius_m)

    def obstacles(self, me: int | None = None) -> list[Obstacle]:
        """Every track but ``me``'s, predicted to now."""
        return [self._obstacle(t) for r, t in self.tracks.items() if r != me]

    def near(
        self, me: int | None, x: float, y: float, v_m_s: float, cfg: FieldConfig
    ) -> list[Obstacle]:
        """The tracks (but ``me``'s) that can repel a robot at (x, y) moving at ``v_m_s``: those
        within ``apf.reach_m`` of it, in track order."""
        if len(self.tracks) < _FILTER_FROM:
            return self.obstacles(me)
        ids, px, py, speed = self._predicted()
        reach = reach_m(v_m_s, 0.0, self.radius_m, cfg)
        # reach_m(v, s) = reach_m(v, 0) + (2 |v| s + s^2) / (2 a_max), per obstacle speed s
        v = abs(v_m_s)
        bound = reach + (2.0 * v * speed + speed * speed) / (2.0 * cfg.a_max_m_s2) + _SLACK_M
        close = np.flatnonzero(np.hypot(px - x, py - y) <= bound)
        return [self._obstacle(self.tracks[r]) for r in ids[close].tolist() if r != me]

    def _predicted(self) -> tuple[np.ndarray, ...]:
        if self._arrays is None:
            ids = np.fromiter(self.tracks, dtype=np.int64, count=len(self.tracks))
            rows = np.array([(t.x, t.y, t.vx, t.vy, t.k) for t in self.tracks.values()])
            x, y, vx, vy, k = rows.T
            ahead = np.minimum(self.k_now - k, TRACK_HORIZON_CYCLES) * self.cycle_s
            self._arrays = (ids, x + vx * ahead, y + vy * ahead, np.hypot(vx, vy))
        return self._arrays
