"""Artificial potential field with moving obstacles, after Ge and Cui 2002 (design §3.3, paper ref. [30]).

The robot is attracted linearly to its goal (F_att = xi * (x_g - x), so Eq. 10's d_big ahead gives
a strong pull; within 1 m of the goal the pull stays at 1 m's worth) and repelled by the other
robots and the walls. The field gives the heading; the speed is v_max, capped so as not to
overshoot the goal and scaled down when repulsion cancels most of the pull.

Repulsion from an obstacle O (Ge and Cui 2002, Section 4): with n the unit vector from the robot to
O, v_ro = (v_robot - v_obs) . n the speed of approach, rho_s the free gap (surface to surface) and
rho_m = v_ro^2 / (2 a_max) the braking distance, the obstacle repels when
0 < rho_s - rho_m < rho_0 and v_ro > 0 with

    F_rep1 = -eta / (rho_s - rho_m)^2 * (1 + v_ro / a_max) * n
    F_rep2 = eta * v_ro * v_perp / (rho_s * a_max * (rho_s - rho_m)^2) * n_perp

F_rep1 pushes away, F_rep2 pushes sideways along the relative velocity's perpendicular part n_perp
so the robot steers around. [ours] Ge and Cui switch repulsion off when the obstacle is not being
approached (v_ro <= 0). At 2 Hz a robot at rest would then drive half a cycle into a neighbour before
the term woke up, so within rho_0 the v_ro -> 0 limit, -eta / rho_s^2 * n, stays on; the force is
continuous at v_ro = 0. A head-on approach (v_perp = 0) sidesteps to the right, like traffic.
Walls are obstacles at rest. Units: m, m/s; forces in metres of "goal pull" (xi = 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from protocol.base import ARENA_X_M, ARENA_Y_M


@dataclass(frozen=True, slots=True)
class Obstacle:
    x: float  # centre, m
    y: float
    vx: float  # velocity, m/s
    vy: float
    radius_m: float


@dataclass(frozen=True, slots=True)
class FieldConfig:
    radius_m: float = 0.15  # this robot's body
    rho0_robot_m: float = 0.45  # d_th: repulsion range between robots (free gap)
    rho0_wall_m: float = 0.15
    eta_robot: float = 0.04  # repulsion gain, m^3: at a 0.1 m gap it matches a 4 m goal pull
    eta_wall: float = 0.004
    a_max_m_s2: float = 0.3
    xi: float = 1.0  # attraction gain: forces are in metres of goal pull
    pull_floor_m: float = 1.0
    min_gap_m: float = 0.01  # rho_s - rho_m is clamped here (force bounded, direction kept)


def attraction(x: float, y: float, gx: float, gy: float, cfg: FieldConfig) -> tuple[float, float]:
    """Linear beyond ``pull_floor_m`` of the goal, constant (conic) inside it.

    [ours] A purely linear pull fades near a parking or casting goal until a parked neighbour's
    repulsion holds the robot short of it; the floor keeps the last stretch reachable.
    """
    dx, dy = gx - x, gy - y
    d = math.hypot(dx, dy)
    if d <= 1e-12:
        return (0.0, 0.0)
    scale = cfg.xi * max(d, cfg.pull_floor_m) / d
    return (scale * dx, scale * dy)


def repulsion(
    x: float,
    y: float,
    vx: float,
    vy: float,
    obs: Obstacle,
    rho0_m: float,
    eta: float,
    cfg: FieldConfig,
) -> tuple[float, float]:
    """Ge-Cui repulsion of one obstacle on the robot at (x, y) moving at (vx, vy)."""
    dx, dy = obs.x - x, obs.y - y
    dist = math.hypot(dx, dy)
    if dist <= 1e-9:
        return (0.0, 0.0)
    nx, ny = dx / dist, dy / dist
    rho_s = dist - cfg.radius_m - obs.radius_m
    rvx, rvy = vx - obs.vx, vy - obs.vy
    v_ro = rvx * nx + rvy * ny
    if v_ro <= 0.0:
        if rho_s >= rho0_m:
            return (0.0, 0.0)
        g = max(rho_s, cfg.min_gap_m)
        f = eta / (g * g)
        return (-f * nx, -f * ny)
    rho_m = v_ro * v_ro / (2.0 * cfg.a_max_m_s2)
    gap = rho_s - rho_m
    if gap >= rho0_m:
        return (0.0, 0.0)
    g = max(gap, cfg.min_gap_m)
    f1 = eta / (g * g) * (1.0 + v_ro / cfg.a_max_m_s2)
    px, py = rvx - v_ro * nx, rvy - v_ro * ny  # perpendicular part of the relative velocity
    v_perp = math.hypot(px, py)
    if v_perp > 1e-9:
        qx, qy = px / v_perp, py / v_perp
    else:
        qx, qy = ny, -nx  # head-on: sidestep to the right of the line of approach
        v_perp = 0.1 * v_ro
    f2 = eta * v_ro * v_perp / (max(rho_s, cfg.min_gap_m) * cfg.a_max_m_s2 * g * g)
    return (-f1 * nx + f2 * qx, -f1 * ny + f2 * qy)


def wall_obstacles(x: float, y: float) -> list[Obstacle]:
    """Each wall as an obstacle point at rest, level with the robot (radius 0)."""
    return [
        Obstacle(0.0, y, 0.0, 0.0, 0.0),
        Obstacle(ARENA_X_M, y, 0.0, 0.0, 0.0),
        Obstacle(x, 0.0, 0.0, 0.0, 0.0),
        Obstacle(x, ARENA_Y_M, 0.0, 0.0, 0.0),
    ]


def total_force(
    x: float,
    y: float,
    vx: float,
    vy: float,
    gx: float,
    gy: float,
    others: Sequence[Obstacle],
    cfg: FieldConfig,
) -> tuple[float, float]:
    """Attraction to the goal plus repulsion of the other robots and the walls."""
    fx, fy = attraction(x, y, gx, gy, cfg)
    for obs in others:
        rx, ry = repulsion(x, y, vx, vy, obs, cfg.rho0_robot_m, cfg.eta_robot, cfg)
        fx += rx
        fy += ry
    for wall in wall_obstacles(x, y):
        rx, ry = repulsion(x, y, vx, vy, wall, cfg.rho0_wall_m, cfg.eta_wall, cfg)
        fx += rx
        fy += ry
    return (fx, fy)


def reach_m(v_robot_m_s: float, v_obs_m_s: float, obs_radius_m: float, cfg: FieldConfig) -> float:
    """The largest centre distance at which another robot can still repel this one.

    ``repulsion`` is zero unless rho_s - rho_m < rho_0 (v_ro > 0) or rho_s < rho_0 (v_ro <= 0),
    with rho_s = dist - radius - obs_radius and rho_m = v_ro^2 / (2 a_max) >= 0. The approach speed
    v_ro = (v_robot - v_obs) . n is at most |v_robot| + |v_obs|, so every obstacle farther than
    rho_0 + radius + obs_radius + (|v_robot| + |v_obs|)^2 / (2 a_max) exerts no force at all.
    """
    v = abs(v_robot_m_s) + abs(v_obs_m_s)
    return cfg.rho0_robot_m + cfg.radius_m + obs_radius_m + v * v / (2.0 * cfg.a_max_m_s2)
