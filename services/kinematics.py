"""The unicycle's dead reckoning over one cycle, shared by the robot and the lab's referee.

A robot whose camera fix is missing estimates its pose from the previous one and the command it
held during the cycle (design §3.1). The world's source referee (services/world_sim/referee.py)
tracks each robot the same way, so that it judges "at the source" from the very pose the robot
itself would estimate: one function, so the two can never drift apart by a rounding.
"""

from __future__ import annotations

import math

Pose = tuple[float, float, float]  # x m, y m, heading rad


def wrap(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (-pi, pi]."""
    a = math.remainder(angle_rad, 2.0 * math.pi)  # in [-pi, pi]
    return math.pi if a == -math.pi else a


def dead_reckon(prev: Pose, v_m_s: float, omega_rad_s: float, dt_s: float) -> Pose:
    """The pose after ``dt_s`` of (v, omega) from ``prev``: the chord at the mid heading."""
    mid = prev[2] + omega_rad_s * dt_s / 2.0
    return (
        prev[0] + v_m_s * math.cos(mid) * dt_s,
        prev[1] + v_m_s * math.sin(mid) * dt_s,
        wrap(prev[2] + omega_rad_s * dt_s),
    )
