"""The Agent core: the controller of one robot (design §3), pure and synchronous.

Per cycle, in both wirings (docs/contracts.md, docs/robot_agent.md):

    queries = agent.reads_for(obs)                 # pure: what the VT store must answer now
    out = agent.step(obs, {q: store.near(...) for q in queries})
    if out.writes: store.write(db, out.writes)     # acknowledged before the command is sent
    send(out.command); publish(out.events)

The agent runs perception (``perception``), the behaviour machine (``behaviours``) and motion
(``pilot``); the Track-Out heading and what is learnt from a Track-Out belong to the run's method
(``methods``, looked up by name in the registry, plug-ins included). ``reads_for`` asks the
method for its queries when a Track-Out starts or ends (success or failure) this cycle. At the
end of a run call ``finish(k)`` to get the record of a Track-Out that was cut short.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from protocol.messages import Behaviour, Command, Observation, RunStarted
from services.misuse import Misuse
from services.robot_agent.behaviours import Transition, advance
from services.robot_agent.events import Event, TrackOutStart, behaviour_event, trackout_record
from services.robot_agent.methods import MethodSetup, Situation, create
from services.robot_agent.params import AgentParams
from services.robot_agent.perception import Percept, Perception
from services.robot_agent.pilot import Pilot
from services.robot_agent.tracks import Tracks
from services.vt_store.types import VT, NearQuery, WriteBatch

_DETECTIONS_KEPT = 64  # detection history a method sees (Situation.detections)


@dataclass(frozen=True, slots=True)
class AgentStep:
    command: Command
    events: list[Event]
    writes: WriteBatch | None


class Agent:
    def __init__(
        self,
        setup: RunStarted,
        robot: int,
        params: AgentParams,
        rng: np.random.Generator,
        db: str | None,
        tracks: Tracks | None = None,
    ) -> None:
        """``tracks``: the agent process's shared camera tracks (services/robot_agent/tracks.py),
        which its host updates from each cycle's frame; None: this agent's own, from each
        observation's others."""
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
        self.method = create(
            self.params.method,
            MethodSetup(setup.run, robot, self.actor, self.params, rng),
        )
        self.perception = Perception(robot, self.start, self.params, tracks)
        self.pilot = Pilot(self.params)
        self.behaviour: Behaviour = "wait"
        self.t_l = 0
        self.x_l, self.y_l, self.psi_l = self.start[0], self.start[1], 0.0
        self.wind_l = (0.0, 0.0)  # averaged absolute wind at the last detection, m/s
        self.detections: deque[int] = deque(maxlen=_DETECTIONS_KEPT)
        self.trackout: TrackOutStart | None = None
        self.n_trackouts = 0
        self.finished = False
        self.last_k: int | None = None  # the cycle last stepped

    @property
    def pose(self) -> tuple[float, float, float] | None:
        return self.perception.pose

    # -- what this cycle will do (pure) -----------------------------------------------------
    def _transition(self, p: Percept) -> Transition:
        # The robot is not told where the source is: the world's referee says when it is there
        # (services/world_sim/referee.py, from the pose this robot estimates of itself).
        at_source = p.at_source
        at_end = math.hypot(p.x - self.end[0], p.y - self.end[1]) <= self.params.goal_tol_m
        return advance(
            self.behaviour,
            self.t_l,
            p.detected,
            at_source,
            at_end,
            self.params.lambda_cycles,
            strict=self.params.success_before_lambda,
        )

    def _situation(self, k: int, p: Percept, t_l: int) -> Situation:
        return Situation(
            k=k,
            x=p.x,
            y=p.y,
            theta=p.theta,
            psi=p.psi,
            wind_u_m_s=p.mean_u_m_s,
            wind_v_m_s=p.mean_v_m_s,
            x_l=self.x_l,
            y_l=self.y_l,
            psi_l=self.psi_l,
            wind_l_u_m_s=self.wind_l[0],
            wind_l_v_m_s=self.wind_l[1],
            t_l=t_l,
            detections=tuple(self.detections),
        )

    def reads_for(self, obs: Observation) -> list[NearQuery]:
        """The near-queries the store must answer before ``step(obs, ...)`` (no state change)."""
        if self.behaviour in ("done", "home"):
            return []
        p = self.perception.peek(obs)
        tr = self._transition(p)
        if tr.start_trackout:
            return self.method.reads_at_start(self._situation(obs.k, p, tr.t_l))
        if tr.end_trackout in ("success", "failure"):
            return self.method.reads_at_end(self._situation(obs.k, p, self.t_l))
        return []

    def preview(self, obs: Observation) -> tuple[Transition, Situation] | None:
        """What ``step(obs, ...)`` will do this cycle, and the Situation its method will see then
        (pure; None once home or done). The research environments ask it to pause before a
        decision (services/research)."""
        if self.behaviour in ("done", "home"):
            return None
        p = self.perception.peek(obs)
        tr = self._transition(p)
        return tr, self._situation(obs.k, p, tr.t_l)

    # -- the cycle --------------------------------------------------------------------------
    def step(self, obs: Observation, reads: dict[NearQuery, list[VT]]) -> AgentStep:
        # Out of order is the shell's bug: it answers a re-sent or stale observation itself
        # (services/robot_agent/service.py) and stops stepping once the run has ended.
        if self.finished:
            raise Misuse(f"step() of agent {self.robot} after finish()")
        if self.last_k is not None and obs.k <= self.last_k:
            raise Misuse(f"step() of agent {self.robot} at cycle {obs.k} after {self.last_k}")
        if obs.robot != self.robot:
            raise ValueError(f"observation for robot {obs.robot} given to agent {self.robot}")
        needed = self.reads_for(obs)
        missing = [q for q in needed if q not in reads]
        if missing:
            raise ValueError(f"reads lack {missing}: answer every query of reads_for(obs)")
        p = self.perception.peek(obs)
        tr = self._transition(p)
        self.perception.commit(obs, p)
        self.last_k = obs.k
        events: list[Event] = []
        writes: WriteBatch | None = None
        old = self.behaviour
        if tr.end_trackout is not None:
            s = self._situation(obs.k, p, self.t_l)
            record, writes = self._end_trackout(s, tr, reads)
            events.append(record)
        if p.detected:
            self.x_l, self.y_l, self.psi_l = p.x, p.y, p.psi
            self.wind_l = (p.mean_u_m_s, p.mean_v_m_s)
            self.detections.append(obs.k)
        self.t_l = tr.t_l
        self.behaviour = tr.new
        if tr.start_trackout:
            self.trackout = TrackOutStart(self.n_trackouts, obs.k, p.x, p.y, self.psi_l)
            self.n_trackouts += 1
            self.method.start(self._situation(obs.k, p, self.t_l), reads)
        if tr.start_casting:
            self.pilot.begin_casting(p, self.x_l, self.y_l)
        if self.behaviour != old:
            events.append(
                behaviour_event(
                    self.setup.run, self.robot, obs, old, self.behaviour, (p.x, p.y), self.t_l
                )
            )
        v, omega = self._control(obs.k, p)
        self.perception.last_cmd = (v, omega)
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
        pose = self.perception.pose
        if self.trackout is None or pose is None:
            return []
        p = Percept(pose[0], pose[1], pose[2], 0.0, 0.0, self.psi_l, False)
        tr = Transition(self.behaviour, self.t_l, end_trackout="cut", t_l_reached=self.t_l)
        record, _ = self._end_trackout(self._situation(k, p, self.t_l), tr, {})
        return [record]

    def _end_trackout(
        self, s: Situation, tr: Transition, reads: dict[NearQuery, list[VT]]
    ) -> tuple[Event, WriteBatch | None]:
        to = self.trackout
        assert to is not None, "a Track-Out ends only after it started"
        outcome = tr.end_trackout
        assert outcome is not None
        ending = self.method.end(s, outcome, tr.t_l_reached, reads)
        record = trackout_record(
            self.setup.run,
            self.robot,
            self.params.method,
            to,
            s.k,
            (s.x, s.y),
            outcome,
            tr.t_l_reached,
            ending,
        )
        self.trackout = None
        return record, ending.writes

    # -- motion -----------------------------------------------------------------------------
    def _control(self, k: int, p: Percept) -> tuple[float, float]:
        b = self.behaviour
        if b in ("wait", "done"):
            return (0.0, 0.0)
        if b == "track_in":
            goal = self.pilot.ahead(p, p.psi + math.pi)  # Eq. 10 along upwind
        elif b == "track_out":
            heading = self.method.heading(self._situation(k, p, self.t_l))
            if heading is None:
                return (0.0, 0.0)  # the method stands still (stay)
            goal = self.pilot.ahead(p, heading)
        elif b == "reacquire":
            goal = self.pilot.casting_goal(p)
        else:  # home
            goal = self.end
        v_last = self.perception.last_cmd[0]
        obstacles = self.perception.obstacles(v_last, self.pilot.field)
        return self.pilot.drive_to(p, goal, v_last, obstacles)
