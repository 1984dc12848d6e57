"""Plume reacquiring by casting (Eq. 11), in the frame of the upwind direction (design §3.3).

Eq. 11 is written for wind along x: goals x_g = x, y_g = y + (-1)^n_t * sgn(y_L - y) * n_t * d_ss
with (x, y) the position where casting began and n_t the number of goals reached. Here x is the
upwind direction at the start of casting and y the crosswind direction to its left, so the goals
lie on the crosswind line through the casting start, alternating sides, each leg d_ss wider.
The first goal (n_t = 1) lies on the side away from x_L, the second on x_L's side, and so on.
[ours] sgn(y_L - y) = 0 (x_L straight up- or downwind) is taken as +1; goals are clipped into the
arena, since an unreachable goal behind a wall would stop the zigzag for good.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.base import ARENA_X_M, ARENA_Y_M
from services.robot_agent.angles import sgn


@dataclass(frozen=True, slots=True)
class Casting:
    x0: float  # casting start, m
    y0: float
    upwind_rad: float  # upwind direction at the start of casting (x axis of Eq. 11's frame)
    side: float  # sgn(y_L - y) in that frame, +1 or -1
    d_ss_m: float
    margin_m: float  # goals stay this far inside the walls

    @staticmethod
    def begin(
        x: float,
        y: float,
        upwind_rad: float,
        x_l: float,
        y_l: float,
        d_ss_m: float,
        margin_m: float,
    ) -> Casting:
        # Crosswind unit vector (left of upwind) is (-sin, cos); y_L - y is x_L's offset along it.
        y_rel = -(x_l - x) * math.sin(upwind_rad) + (y_l - y) * math.cos(upwind_rad)
        side = sgn(y_rel) if abs(y_rel) > 1e-9 else 1.0
        return Casting(x, y, upwind_rad, side, d_ss_m, margin_m)

    def goal(self, n_t: int) -> tuple[float, float]:
        """Eq. 11 goal after n_t goals reached (n_t >= 1), in world coordinates, clipped."""
        offset = (-1.0) ** n_t * self.side * n_t * self.d_ss_m
        gx = self.x0 - offset * math.sin(self.upwind_rad)
        gy = self.y0 + offset * math.cos(self.upwind_rad)
        m = self.margin_m
        return (min(max(gx, m), ARENA_X_M - m), min(max(gy, m), ARENA_Y_M - m))
