"""The fixed Track-Out methods: BUS (Eq. 1), rBUS (Eq. 9) and the stay control (design §3.4, 3.7).

BUS, every cycle of the Track-Out: theta(k) = psi(k) + pi + beta(k) with
beta(k) = bias * sgn(wrap(psi(k) - angle(x(k) -> x_L))). rBUS reverses the sign. In the paper's
Fig. 2 case (wind turned anticlockwise after the robot left x_L upwind) BUS gives beta = +bias:
the robot turns anticlockwise, away from the departing plume; rBUS turns it towards the plume.
Early in a Track-Out the bearing to x_L lies within a few degrees of psi, so the sign flips with
noise from cycle to cycle; that is the method as published and is kept (design §3.4).
"""

from __future__ import annotations

import math

from services.robot_agent.angles import bearing, sgn, wrap

# Below this distance from x_L the bearing to it is noise, and sgn is taken as 0 (beta = 0).
_SAME_POINT_M = 1e-9


def bus_bias(
    psi_rad: float, x: float, y: float, x_l: float, y_l: float, bias_rad: float, reverse: bool
) -> float:
    """beta(k) of Eq. 1 (reverse=False) or Eq. 9 (reverse=True)."""
    if math.hypot(x_l - x, y_l - y) < _SAME_POINT_M:
        return 0.0
    s = sgn(wrap(psi_rad - bearing(x, y, x_l, y_l)))
    return (-s if reverse else s) * bias_rad


def bus_heading(psi_rad: float, beta_rad: float) -> float:
    """theta(k) = psi(k) + pi + beta(k)."""
    return wrap(psi_rad + math.pi + beta_rad)
