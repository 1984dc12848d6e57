"""Angle arithmetic (design §2): radians counter-clockwise from +x, compared only after wrapping."""

from __future__ import annotations

import math


def wrap(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (-pi, pi]."""
    a = math.remainder(angle_rad, 2.0 * math.pi)  # in [-pi, pi]
    return math.pi if a == -math.pi else a


def sgn(value: float) -> float:
    """Sign with sgn(0) = 0, as Eq. 1 and Eq. 11 use it."""
    return (value > 0.0) - (value < 0.0)


def bearing(x0: float, y0: float, x1: float, y1: float) -> float:
    """Angle of the vector from (x0, y0) to (x1, y1)."""
    return math.atan2(y1 - y0, x1 - x0)
