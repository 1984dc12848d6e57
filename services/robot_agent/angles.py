"""Angle arithmetic (design §2): radians counter-clockwise from +x, compared only after wrapping."""

from __future__ import annotations

import math

from services.kinematics import wrap  # (-pi, pi]; there, as the world's referee needs it too

__all__ = ["sgn", "wrap"]


def sgn(value: float) -> float:
    """Sign with sgn(0) = 0, as Eq. 1 and Eq. 11 use it."""
    return (value > 0.0) - (value < 0.0)


def bearing(x0: float, y0: float, x1: float, y1: float) -> float:
    """Angle of the vector from (x0, y0) to (x1, y1)."""
    return math.atan2(y1 - y0, x1 - x0)
