"""Rotate-then-drive low-level controller (design §3.3, Motion).

The robot turns in place towards the heading the potential field asks for, at up to the turn
rate, and drives only once the remaining error can be closed within one cycle; then it drives at
up to v_max, correcting the small rest of the error on the way (the command is a unicycle
(v, omega) held for one cycle). A 90 deg turn at 30 deg/s therefore costs six cycles of standing. With an instant turn rate (``inf``) the turn costs nothing.
"""

from __future__ import annotations

import math

from services.robot_agent.angles import wrap


def rotate_then_drive(
    heading_rad: float,
    want_heading_rad: float,
    want_speed_m_s: float,
    v_max_m_s: float,
    turn_rate_rad_s: float,
    cycle_s: float,
) -> tuple[float, float]:
    """(v m/s, omega rad/s) for one cycle."""
    err = wrap(want_heading_rad - heading_rad)
    if math.isinf(turn_rate_rad_s):
        # Instant turning: the world applies omega * cycle_s at the start of the cycle, so the
        # robot faces the wanted heading and drives the whole cycle.
        return (min(max(want_speed_m_s, 0.0), v_max_m_s), err / cycle_s)
    max_turn = turn_rate_rad_s * cycle_s
    if abs(err) > max_turn:
        return (0.0, math.copysign(turn_rate_rad_s, err))
    speed = min(max(want_speed_m_s, 0.0), v_max_m_s) * math.cos(err)
    return (speed, err / cycle_s)


def drive_speed(goal_dist_m: float, pull_share: float, v_max_m_s: float, cycle_s: float) -> float:
    """v_max, but no farther than the goal in one cycle, and scaled by the share of the goal pull
    that survives the repulsion (``pull_share`` = |F_total| / |F_att|, capped at 1)."""
    return min(v_max_m_s, goal_dist_m / cycle_s) * min(max(pull_share, 0.0), 1.0)
