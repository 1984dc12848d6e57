"""The overhead camera (design §4): every robot's pose with centimetre noise, some frames missed.

One frame per control cycle gives each robot a fix (x, y with ``cam_pos_noise_m`` std per axis,
heading with ``cam_heading_noise_deg`` std) or, with probability ``cam_miss_prob``, no fix at all:
that robot is then absent from every observation of the cycle (its own ``own`` is None).
Each robot's fix draws from its own generator (one per robot index, spawned from the world's
camera stream), so adding robots does not change robot 0's fixes. Fixes are clipped to the wire's arena margin so an honest noisy pose is always a valid message.
"""

from __future__ import annotations

import math

import numpy as np

from protocol.base import ARENA_MARGIN_M
from services.world_sim.params import WorldParams
from services.world_sim.sensors import RobotNoise


class Camera:
    def __init__(
        self, p: WorldParams, arena_m: tuple[float, float], rngs: list[np.random.Generator]
    ) -> None:
        # Per robot and frame: the fix's noise (x, y, heading), then the draw that misses it.
        self.noise = RobotNoise(rngs, lambda g: (g.standard_normal(3), g.random()))
        self._pos = p.cam_pos_noise_m
        self._head = math.radians(p.cam_heading_noise_deg)
        self._miss = p.cam_miss_prob
        self._arena = arena_m

    def frame(
        self, z: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, theta, seen) of one frame for robots at ``z`` (complex) heading ``theta``."""
        n = len(z)
        drawn = self.noise.take()
        noise = np.array([fix for fix, _ in drawn]).T.reshape(3, n)
        seen = np.array([miss for _, miss in drawn]).reshape(n) >= self._miss
        m = ARENA_MARGIN_M * 0.9
        x = np.clip(z.real + self._pos * noise[0], -m, self._arena[0] + m)
        y = np.clip(z.imag + self._pos * noise[1], -m, self._arena[1] + m)
        th = np.angle(np.exp(1j * (theta + self._head * noise[2])))
        return x, y, th, seen

    def remove(self, index: int) -> None:
        self.noise.remove(index)
