"""The Agent core: the controller of one robot (SPEC 3), pure and synchronous.

Per cycle, in both wirings (docs/contracts.md):

    queries = agent.reads_for(obs)                 # pure: what the VT store must answer now
    out = agent.step(obs, {q: store.near(...) for q in queries})
    if out.writes: store.write(db, out.writes)     # acknowledged before the command is sent
    send(out.command); publish(out.events)

``reads_for`` asks for the VTs within d_th of s when a VTF Track-Out starts this cycle, and for
those within d_th of s' (for max Q') when an epsilon-greedy Track-Out ends; with a shared
database (cVTF) also for those within d_th of s again (the current Q of the VTs the decision
used, for Eq. 7, since other robots may have moved them). At the end of a run call ``finish(k)`` to get the
record of a Track-Out that was cut short.

Own pose: the camera fix, or dead reckoning from the previous command when the camera missed a
frame. Other robots: their camera fixes, with a velocity from successive fixes (for the potential
field's relative velocity), predicted forward over missed frames.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from protocol.base import ARENA_X_M, ARENA_Y_M, Point
from protocol.messages import (
    Behaviour,
    BehaviourEvent,
    Command,
    Observation,
    RunStarted,
    TrackOutRecord,
)
from services.robot_agent import vtf
from services.robot_agent.angles import wrap
from services.robot_agent.apf import FieldConfig, Obstacle, total_force
from services.robot_agent.behaviours import Transition, advance
from services.robot_agent.casting import Casting
from services.robot_agent.detection import Detector
from services.robot_agent.motion import drive_speed, rotate_then_drive
from services.robot_agent.params import AgentParams
from services.robot_agent.trackout import bus_bias, bus_heading
from services.robot_agent.wind_estimate import WindEstimate, absolute_wind, direction
from services.vt_store.types import VT, Insert, NearQuery, VTId, WriteBatch, vt_id

Event = BehaviourEvent | TrackOutRecord
RecordBranch = Literal["greedy", "explore", "random", "fixed", "stay"]
_TRACK_HORIZON_CYCLES = 4  # predict another robot's position over at most this many missed frames
_EVENT_MARGIN_M = 0.45  # event positions are clipped into the arena plus this (protocol bounds)


@dataclass(frozen=True, slots=True)
class AgentStep:
    command: Command
    events: list[Event]
    writes: WriteBatch | None


@dataclass(frozen=True, slots=True)
class _Percept:
    x: float
    y: float
    theta: float
    u_abs: float  # this cycle's absolute wind sample, m/s
    v_abs: float
    psi: float  # direction of the averaged absolute wind (downwind)
    detected: bool


@dataclass(slots=True)
class _Track:
    x: float
    y: float
    vx: float
    vy: float
    k: int


@dataclass(slots=True)
class _TrackOut:
    index: int
    k_start: int
    sx: float
    sy: float
    psi_l: float
    heading: float = 0.0  # VTF: fixed heading
    decision: vtf.Decision | None = None
    biases: list[float] = field(default_factory=list)  # BUS/rBUS: per-cycle bias


class Agent:
    def __init__(
        self,
        setup: RunStarted,
        robot: int,
        params: AgentParams,
        rng: np.random.Generator,
        db: str | None,
    ) -> None:
        mine = [r for r in setup.robots if r.robot == robot]
        if not mine:
            raise ValueError(f"robot {robot} is not in run {setup.run}'s setup")
        self.setup = setup
        self.robot = robot
        self.params = params.with_run(setup.cycle_s, setup.request.time_limit_s)
        self.rng = rng
        self.db = db
        self.actor = f"r{robot}"
        self.start = (mine[0].start.x, mine[0].start.y)
        self.end = (mine[0].end.x, mine[0].end.y)
        self.source = (setup.source.x, setup.source.y)
        p = self.params
        self.field = FieldConfig(radius_m=p.robot_radius_m, rho0_robot_m=p.d_th_m)
        self.detector = Detector(p.delta, p.detection_margin)
        self.wind = WindEstimate(p.wind_samples)
        self.behaviour: Behaviour = "wait"
        self.t_l = 0
        self.x_l, self.y_l, self.psi_l = self.start[0], self.start[1], 0.0
        self.pose: tuple[float, float, float] | None = None
        self.last_cmd = (0.0, 0.0)  # (v m/s, omega rad/s) held during the last cycle
        self.tracks: dict[int, _Track] = {}
        self.trackout: _TrackOut | None = None
        self.n_trackouts = 0
        self.casting: Casting | None = None
        self.n_t = 0
        self.goal_cycles = 0  # cycles spent on the current casting goal
        self.finished = False
        self.k_now = 0

    # -- perception (pure) ------------------------------------------------------------------
    def _perceive(self, obs: Observation) -> _Percept:
        v, omega = self.last_cmd
        dt = self.params.cycle_s
        if self.pose is None:
            prev = (self.start[0], self.start[1], 0.0)
        else:
            prev = self.pose
        mid = prev[2] + omega * dt / 2.0
        if obs.own is not None:
            x, y, theta = obs.own.x, obs.own.y, obs.own.theta
        else:  # dead reckoning over a missed camera frame
            x = prev[0] + v * math.cos(mid) * dt
            y = prev[1] + v * math.sin(mid) * dt
            theta = wrap(prev[2] + omega * dt)
        u_abs, v_abs = absolute_wind(obs.wind_rel_u, obs.wind_rel_v, v, mid)
        mu, mv = self.wind.with_sample(u_abs, v_abs)
        return _Percept(x, y, theta, u_abs, v_abs, direction(mu, mv), self.detector.peek(obs.gas))

    def _transition(self, p: _Percept) -> Transition:
        at_source = math.hypot(p.x - self.source[0], p.y - self.source[1]) <= self.params.d_th_m
        at_end = math.hypot(p.x - self.end[0], p.y - self.end[1]) <= self.params.goal_tol_m
        return advance(
            self.behaviour, self.t_l, p.detected, at_source, at_end, self.params.lambda_cycles
        )

    def _end_queries(self, p: _Percept) -> list[NearQuery]:
        to = self.trackout
        if to is None or to.decision is None or to.decision.branch == "random":
            return []
        r = self.params.d_th_m
        qs = [NearQuery(p.x, p.y, r)]
        # A shared database (cVTF) may have moved the Q of the VTs the decision used: read them
        # again for Eq. 7. A private one cannot have changed since the decision.
        if self.params.shared_db and (to.sx, to.sy) != (p.x, p.y):
            qs.append(NearQuery(to.sx, to.sy, r))
        return qs

    def reads_for(self, obs: Observation) -> list[NearQuery]:
        """The near-queries the store must answer before ``step(obs, ...)`` (no state change)."""
        if not self.params.learns or self.behaviour in ("done", "home"):
            return []
        p = self._perceive(obs)
        tr = self._transition(p)
        if tr.start_trackout:
            return [NearQuery(p.x, p.y, self.params.d_th_m)]
        if tr.end_trackout in ("success", "failure"):
            return self._end_queries(p)
        return []

    # -- the cycle --------------------------------------------------------------------------
    def step(self, obs: Observation, reads: dict[NearQuery, list[VT]]) -> AgentStep:
        if obs.robot != self.robot:
            raise ValueError(f"observation for robot {obs.robot} given to agent {self.robot}")
        needed = self.reads_for(obs)
        missing = [q for q in needed if q not in reads]
        if missing:
            raise ValueError(f"reads lack {missing}: answer every query of reads_for(obs)")
        p = self._perceive(obs)
        tr = self._transition(p)
        # commit the perception
        self.pose = (p.x, p.y, p.theta)
        self.wind.add(p.u_abs, p.v_abs)
        self.detector.update(obs.gas)
        self._update_tracks(obs)
        events: list[Event] = []
        writes: WriteBatch | None = None
        old = self.behaviour
        if tr.end_trackout is not None:
            record, writes = self._end_trackout(obs.k, p, tr, reads)
            events.append(record)
        if p.detected:
            self.x_l, self.y_l, self.psi_l = p.x, p.y, p.psi
        self.t_l = tr.t_l
        self.behaviour = tr.new
        if tr.start_trackout:
            self._start_trackout(obs.k, p, reads)
        if tr.start_casting:
            self.casting = Casting.begin(
                p.x,
                p.y,
                wrap(p.psi + math.pi),
                self.x_l,
                self.y_l,
                self.params.d_ss_m,
                self.params.robot_radius_m + 0.1,
            )
            self.n_t, self.goal_cycles = 1, 0
        if self.behaviour != old:
            events.append(self._behaviour_event(obs, old, p))
        v, omega = self._control(p)
        self.last_cmd = (v, omega)
        cmd = Command(
            run=self.setup.run,
            robot=self.robot,
            k=obs.k,
            v_m_s=v,
            omega_rad_s=omega,
            done=self.behaviour == "done",
        )
        return AgentStep(command=cmd, events=events, writes=writes)

    def finish(self, k: int) -> list[Event]:
        """The run ended at cycle k: the record of a Track-Out still under way, outcome "cut"."""
        if self.finished:
            return []
        self.finished = True
        if self.trackout is None or self.pose is None:
            return []
        p = _Percept(self.pose[0], self.pose[1], self.pose[2], 0.0, 0.0, self.psi_l, False)
        tr = Transition(self.behaviour, self.t_l, end_trackout="cut", t_l_reached=self.t_l)
        record, _ = self._end_trackout(k, p, tr, {})
        return [record]

    # -- Track-Outs -------------------------------------------------------------------------
    def _start_trackout(self, k: int, p: _Percept, reads: dict[NearQuery, list[VT]]) -> None:
        to = _TrackOut(self.n_trackouts, k, p.x, p.y, self.psi_l)
        self.n_trackouts += 1
        if self.params.learns:
            near = reads[NearQuery(p.x, p.y, self.params.d_th_m)]
            est = vtf.estimate(near, p.x, p.y, self.psi_l, self.params)
            to.decision = vtf.decide(est, self.params, self.rng)
            to.heading = vtf.heading(self.psi_l, to.decision.bias_rad)
        self.trackout = to

    def _end_trackout(
        self, k: int, p: _Percept, tr: Transition, reads: dict[NearQuery, list[VT]]
    ) -> tuple[TrackOutRecord, WriteBatch | None]:
        to = self.trackout
        assert to is not None, "a Track-Out ends only after it started"
        params = self.params
        outcome = tr.end_trackout
        assert outcome is not None
        writes: WriteBatch | None = None
        stored = False
        branch: RecordBranch
        if to.decision is not None:
            bias, branch = to.decision.bias_rad, to.decision.branch
            q_chosen, n_nearby = to.decision.q, to.decision.n_nearby
            if outcome != "cut":
                writes, stored = self._learn(k, p, tr, to, to.decision, reads)
        elif params.method == "stay":
            bias, branch, q_chosen, n_nearby = 0.0, "stay", 0.0, 0
        else:
            bias = math.fsum(to.biases) / len(to.biases) if to.biases else 0.0
            branch, q_chosen, n_nearby = "fixed", 0.0, 0
        signs = [b for b in to.biases if b != 0.0]
        flips = sum(1 for a, b in itertools.pairwise(signs) if (a > 0) != (b > 0))
        record = TrackOutRecord(
            run=self.setup.run,
            robot=self.robot,
            index=to.index,
            method=params.method,
            k_start=to.k_start,
            k_end=k,
            outcome=outcome,
            t_l=tr.t_l_reached,
            bias_rad=bias,
            branch=branch,
            sign_flips=flips,
            start=self._point(to.sx, to.sy),
            end=self._point(p.x, p.y),
            source_dist_start_m=math.hypot(to.sx - self.source[0], to.sy - self.source[1]),
            source_dist_end_m=math.hypot(p.x - self.source[0], p.y - self.source[1]),
            psi_l_rad=to.psi_l,
            n_nearby=n_nearby,
            q_chosen=q_chosen,
            stored=stored,
        )
        self.trackout = None
        return record, writes

    def _learn(
        self,
        k: int,
        p: _Percept,
        tr: Transition,
        to: _TrackOut,
        decision: vtf.Decision,
        reads: dict[NearQuery, list[VT]],
    ) -> tuple[WriteBatch | None, bool]:
        """Policy evaluation (Fig. 5 lines 9 to 16) as one write batch."""
        params = self.params
        success = tr.end_trackout == "success"
        reward = float(params.lambda_cycles - tr.t_l_reached) if success else 0.0
        max_next = 0.0
        fresh: dict[VTId, float] | None = None
        if decision.branch != "random":
            qs = self._end_queries(p)
            est_next = vtf.estimate(reads[qs[0]], p.x, p.y, p.psi, params)
            max_next = vtf.max_q(est_next, params)
            if params.shared_db:
                near_s = reads[qs[1]] if len(qs) > 1 else reads[qs[0]]
                used = {vid for vid, _, _ in decision.members}
                fresh = {vt.id: vt.q for vt in near_s if vt.id in used}
        q_new, deltas = vtf.evaluate(decision, reward, max_next, fresh, params)
        stored = success or params.store_failures
        inserts = (
            [Insert(vt_id(k, self.robot, self.actor), to.sx, to.sy, p.x, p.y, q_new)]
            if stored
            else []
        )
        if not inserts and not deltas:
            return None, False
        return WriteBatch(k=k, actor=self.actor, inserts=inserts, deltas=deltas), stored

    # -- motion -----------------------------------------------------------------------------
    def _control(self, p: _Percept) -> tuple[float, float]:
        params = self.params
        b = self.behaviour
        if b in ("wait", "done"):
            return (0.0, 0.0)
        if b == "track_in":
            goal = self._ahead(p, p.psi + math.pi)  # Eq. 10 along upwind
        elif b == "track_out":
            to = self.trackout
            assert to is not None
            if params.method == "stay":
                return (0.0, 0.0)
            if to.decision is not None:
                goal = self._ahead(p, to.heading)
            else:
                beta = bus_bias(
                    p.psi,
                    p.x,
                    p.y,
                    self.x_l,
                    self.y_l,
                    params.bus_bias_rad,
                    reverse=params.method == "rbus",
                )
                to.biases.append(beta)
                goal = self._ahead(p, bus_heading(p.psi, beta))
        elif b == "reacquire":
            goal = self._casting_goal(p)
        else:  # home
            goal = self.end
        return self._drive_to(p, goal)

    def _ahead(self, p: _Percept, theta: float) -> tuple[float, float]:
        d = self.params.d_big_m
        return (p.x + d * math.cos(theta), p.y + d * math.sin(theta))

    def _casting_goal(self, p: _Percept) -> tuple[float, float]:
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

    def _drive_to(self, p: _Percept, goal: tuple[float, float]) -> tuple[float, float]:
        params = self.params
        v = self.last_cmd[0]
        mid = p.theta  # velocity now: the last command along the current heading
        vx, vy = v * math.cos(mid), v * math.sin(mid)
        fx, fy = total_force(p.x, p.y, vx, vy, goal[0], goal[1], self._obstacles(), self.field)
        want = math.atan2(fy, fx)
        dist = math.hypot(goal[0] - p.x, goal[1] - p.y)
        pull = self.field.xi * max(dist, self.field.pull_floor_m)
        speed = drive_speed(dist, math.hypot(fx, fy) / pull, params.v_max_m_s, params.cycle_s)
        return rotate_then_drive(
            p.theta, want, speed, params.v_max_m_s, params.turn_rate_rad_s, params.cycle_s
        )

    def _update_tracks(self, obs: Observation) -> None:
        dt = self.params.cycle_s
        for pose in obs.others:
            if pose.robot == self.robot:
                continue
            old = self.tracks.get(pose.robot)
            if old is None or obs.k <= old.k:
                self.tracks[pose.robot] = _Track(pose.x, pose.y, 0.0, 0.0, obs.k)
                continue
            span = (obs.k - old.k) * dt
            # Half of each new difference: camera noise on one difference is ~4 cm/s per axis.
            vx = 0.5 * old.vx + 0.5 * (pose.x - old.x) / span
            vy = 0.5 * old.vy + 0.5 * (pose.y - old.y) / span
            self.tracks[pose.robot] = _Track(pose.x, pose.y, vx, vy, obs.k)
        self.k_now = obs.k

    def _obstacles(self) -> list[Obstacle]:
        dt = self.params.cycle_s
        out = []
        for t in self.tracks.values():
            ahead = min(self.k_now - t.k, _TRACK_HORIZON_CYCLES) * dt
            out.append(
                Obstacle(
                    t.x + t.vx * ahead, t.y + t.vy * ahead, t.vx, t.vy, self.params.robot_radius_m
                )
            )
        return out

    # -- events -----------------------------------------------------------------------------
    @staticmethod
    def _point(x: float, y: float) -> Point:
        m = _EVENT_MARGIN_M
        return Point(x=min(max(x, -m), ARENA_X_M + m), y=min(max(y, -m), ARENA_Y_M + m))

    def _behaviour_event(self, obs: Observation, old: Behaviour, p: _Percept) -> BehaviourEvent:
        pt = self._point(p.x, p.y)
        return BehaviourEvent(
            run=self.setup.run,
            robot=self.robot,
            k=obs.k,
            t_s=obs.t_s,
            old=old,
            new=self.behaviour,
            x=pt.x,
            y=pt.y,
            t_l=self.t_l,
        )
