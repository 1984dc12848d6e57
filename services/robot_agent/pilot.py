"""From a goal to a command: Eq. 10 goals along a heading, the Eq. 11 casting goals, and the
potential field with rotate-then-drive (design §3.3)."""

from __future__ import annotations

import math

from services.robot_agent.angles import wrap
from services.robot_agent.apf import FieldConfig, Obstacle, total_force
from services.robot_agent.casting import Casting
from services.robot_agent.motion import drive_speed, rotate_then_drive
from services.robot_agent.params import AgentParams
from services.robot_agent.perception import Percept

Goal = tuple[float, float]


class Pilot:
    def __init__(self, params: AgentParams) -> None:
        self.params = params
        self.field = FieldConfig(radius_m=params.robot_radius_m, rho0_robot_m=params.d_th_m)
        self.casting: Casting | None = None
        self.n_t = 0
        self.goal_cycles = 0  # cycles spent on the current casting goal

    def ahead(self, p: Percept, theta: float) -> Goal:
        """Eq. 10: a goal d_big ahead along heading theta."""
        d = self.params.d_big_m
        return (p.x + d * math.cos(theta), p.y + d * math.sin(theta))

    def begin_casting(self, p: Percept, x_l: float, y_l: float) -> None:
        params = self.params
        self.casting = Casting.begin(
            p.x, p.y, wrap(p.psi + math.pi), x_l, y_l, params.d_ss_m, params.robot_radius_m + 0.1
        )
        self.n_t, self.goal_cycles = 1, 0

    def casting_goal(self, p: Percept) -> Goal:
        """Eq. 11: move on to the next goal once this one is reached (or plainly unreachable)."""
        casting = self.casting
        assert casting is not None
        params = self.params
        goal = casting.goal(self.n_t)
        self.goal_cycles += 1
        leg_m = 2.0 * self.n_t * params.d_ss_m
        # [ours] a goal blocked by a parked robot would stop casting for good: give up on a goal
        # after twice the time a clear leg (with a half turn) takes.
        budget = (
            2.0 * (leg_m / params.v_max_m_s + math.pi / params.turn_rate_rad_s) / params.cycle_s
        )
        reached = math.hypot(goal[0] - p.x, goal[1] - p.y) <= params.goal_tol_m
        if reached or self.goal_cycles > budget:
            self.n_t += 1
            self.goal_cycles = 0
            goal = casting.goal(self.n_t)
        return goal

    def drive_to(
        self, p: Percept, goal: Goal, v_last_m_s: float, obstacles: list[Obstacle]
    ) -> tuple[float, float]:
        """(v m/s, omega rad/s) towards goal through the potential field."""
        params = self.params
        mid = p.theta  # velocity now: the last command along the current heading
        vx, vy = v_last_m_s * math.cos(mid), v_last_m_s * math.sin(mid)
        fx, fy = total_force(p.x, p.y, vx, vy, goal[0], goal[1], obstacles, self.field)
        want = math.atan2(fy, fx)
        dist = math.hypot(goal[0] - p.x, goal[1] - p.y)
        pull = self.field.xi * max(dist, self.field.pull_floor_m)
        speed = drive_speed(dist, math.hypot(fx, fy) / pull, params.v_max_m_s, params.cycle_s)
        return rotate_then_drive(
            p.theta, want, speed, params.v_max_m_s, params.turn_rate_rad_s, params.cycle_s
        )
