"""One run in process that pauses before the controlled robots' decisions (the environments' core).

The same cores and the same order as the in-process runner (docs/contracts.md): per cycle k, in
robot id order, the store answers each agent's ``reads_for`` (the snapshot before k), the agent
steps, its writes are applied (visible from k + 1), then the world steps. The inversion of
control is a generator: before stepping cycle k it asks every controlled robot's agent what the
cycle will do (``Agent.preview``, pure); if one of them decides now, it yields their observations
and waits for the actions, which the robots' methods (``EnvPolicy``) then use in ``step``.

A decision is the start of a Track-Out (``level="trackout"``, TrackOut-v0) or every cycle of one
(``level="cycle"``, TrackOutCycle-v0: at most lambda - 2 per Track-Out). The other robots run the
request's method. A controlled robot runs ``policy`` (no database) or ``cpolicy`` (the shared
one), with its decisions supplied from outside instead of by a policy callable.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Iterable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from protocol.messages import Command, Observation, RunEnded, RunRequest, RunStarted, TrackOutRecord
from protocol.methods import Family
from services.research.observation import Obs, observation
from services.research.policy_method import PolicyMethod, SharedPolicyMethod, reward
from services.robot_agent import Agent, AgentParams
from services.robot_agent.methods.base import Reads, Situation
from services.seeding import robot_rng
from services.tracker.metrics import with_source_distances
from services.vt_store import InprocStore
from services.vt_store.types import VT, NearQuery
from services.world_sim.world import World

Level = Literal["trackout", "cycle"]
CONTROLLED_METHODS = ("policy", "cpolicy")


class EnvPolicy(PolicyMethod):
    """A policy method whose actions come from outside (the environment), one per decision."""

    def __init__(self, base: PolicyMethod, level: Level) -> None:
        super().__init__(base.setup)
        self.level: Level = level
        self.offered: Obs | None = None  # the observation the environment was given
        self.action: object | None = None  # ... and the action it answered
        self.near_at_start: list[VT] | None = None  # the VTs the Track-Out's start saw
        self.biases: list[float] = []  # cycle level: the headings' offsets (rad)

    def offer(self, s: Situation, reads: Reads) -> Obs:
        """The observation of a decision at s, built as ``PolicyMethod.observe`` builds it (the
        cycles after the first see the VTs the start saw: they read nothing)."""
        learns = self.family.learns
        if learns and self.near_query(s) in reads:
            self.offered = self.observe(s, reads)
        else:
            self.offered = observation(s, self.params, self.near_at_start if learns else None)
        return self.offered

    def decide(self, obs: Obs) -> object:
        offered, action = self.offered, self.action
        self.offered = self.action = None
        if offered is None or action is None:
            raise RuntimeError("a decision the environment was not asked for")
        # The agent's own observation at the decision is the one the environment handed out.
        assert np.array_equal(obs, offered), "agent and environment observations differ"
        return action

    def start(self, s: Situation, reads: Reads) -> None:
        if self.family.learns:
            self.near_at_start = list(reads[self.near_query(s)])
        if self.level == "trackout":
            super().start(s, reads)
        else:  # the heading comes cycle by cycle; the record's bias is their mean
            self.start_xy = (s.x, s.y)
            self.biases = []

    def heading(self, s: Situation) -> float | None:
        if self.level == "trackout":
            return self.heading_rad
        assert self.offered is not None, "every cycle of a Track-Out is a decision"
        self.last_observation = self.offered
        offset = float(np.asarray(self.decide(self.offered), dtype=np.float64).reshape(-1)[0])
        beta = max(-1.0, min(1.0, offset)) * math.pi  # theta = psi_L + pi + beta
        self.biases.append(beta)
        self.bias_rad = math.fsum(self.biases) / len(self.biases)
        return s.psi_l + math.pi + beta


class _EnvShared(EnvPolicy, SharedPolicyMethod):
    family: ClassVar[Family] = SharedPolicyMethod.family


@dataclass(frozen=True, slots=True)
class Decision:
    robot: int
    observation: Obs


@dataclass(slots=True)
class Pause:
    """Where the run stopped: the decisions to make now, and what happened since the last pause."""

    decisions: list[Decision]
    rewards: dict[int, float] = field(default_factory=dict)  # per controlled robot, Eq. 2
    finished: list[int] = field(default_factory=list)  # controlled robots now home or done
    ended: RunEnded | None = None  # the run is over (every robot stops)


class PausedRun:
    """A run whose controlled robots (None: all) take their decisions from ``resume(actions)``."""

    def __init__(
        self,
        request: RunRequest,
        controlled: Iterable[int] | None,
        method: str = "policy",
        level: Level = "trackout",
    ) -> None:
        if method not in CONTROLLED_METHODS:
            raise ValueError(f"a controlled robot runs one of {CONTROLLED_METHODS}, not {method!r}")
        self.request = request
        self.world = World(request, sim_id="research")
        started: RunStarted = self.world.started
        self.started = started
        ids = {s.robot for s in started.robots}
        self.controlled = sorted(ids if controlled is None else set(controlled))
        if not set(self.controlled) <= ids:
            raise ValueError(f"robots {self.controlled} are not all in the run ({sorted(ids)})")
        base = AgentParams.from_params(request.params, request.method)
        self.store = InprocStore(capacity=base.fifo_n)
        self.agents: dict[int, Agent] = {}
        self.methods: dict[int, EnvPolicy] = {}
        for s in started.robots:
            name = method if s.robot in self.controlled else request.method
            params = AgentParams.from_params(request.params, name)
            rng = robot_rng(request.seed, s.robot)
            agent = Agent(started.briefing(), s.robot, params, rng, self._database(s.robot, params))
            if s.robot in self.controlled:
                cls = _EnvShared if params.shared_db else EnvPolicy
                assert isinstance(agent.method, PolicyMethod)
                # The environment's decisions replace the policy callable: same class of
                # method, same observation builder, same record (method "policy"/"cpolicy").
                agent.method = self.methods[s.robot] = cls(agent.method, level)
            self.agents[s.robot] = agent
        self.level = level
        self.lambda_cycles = base.lambda_cycles
        self.records: list[TrackOutRecord] = []
        self._live = set(self.controlled)
        self.k = 0  # the cycle of the latest pause
        self._gen = self._cycles()
        self._pending: list[Decision] = []

    def _database(self, robot: int, params: AgentParams) -> str | None:
        """As the wirings pick it (docs/robot_agent.md); a shared one the world did not name (the
        others do not share) gets a name of its own."""
        if not params.learns:
            return None
        if params.shared_db:
            return self.started.vt_db or f"{self.started.run}-shared"
        return f"{self.started.run}-r{robot}"

    # -- driving ----------------------------------------------------------------------------
    @property
    def pending(self) -> list[Decision]:
        """The decisions of the latest pause, waiting for ``resume``."""
        return list(self._pending)

    def begin(self) -> Pause:
        """Run to the first pause."""
        return next(self._gen)

    def resume(self, actions: Mapping[int, object]) -> Pause:
        """Give the pending decisions their actions (others in ``actions`` are ignored) and run
        to the next pause. After a pause with ``ended`` or with every robot finished, do not."""
        for d in self._pending:
            if d.robot not in actions:
                raise KeyError(f"no action for robot {d.robot}, which decides now")
            self.methods[d.robot].action = actions[d.robot]
        return self._gen.send(None)

    def _cycles(self) -> Generator[Pause, None, None]:
        pause = Pause([])
        obs = self.world.reset()
        while self.world.ended is None and self._live:
            ordered = sorted(obs, key=lambda o: o.robot)
            self.k = ordered[0].k if ordered else self.k
            reads = {o.robot: self._reads(o) for o in ordered}
            decisions = [d for o in ordered if (d := self._decision(o, reads[o.robot]))]
            if decisions:
                pause.decisions = self._pending = decisions
                yield pause
                pause = Pause([])
            commands: dict[int, Command] = {}
            for o in ordered:
                commands[o.robot] = self._step(o, reads[o.robot], pause)
            for robot in sorted(self._live):
                if self.agents[robot].behaviour in ("home", "done"):
                    self._live.discard(robot)
                    pause.finished.append(robot)
            obs, _ = self.world.step(commands)
        ended = self.world.ended
        if ended is not None:
            for robot in sorted(self.agents):
                self._collect(self.agents[robot].finish(ended.k), pause)
        pause.ended = ended
        pause.finished.extend(sorted(self._live))
        self._live.clear()
        self._pending = []
        yield pause

    def _reads(self, o: Observation) -> dict[NearQuery, list[VT]]:
        agent = self.agents[o.robot]
        db = agent.db
        queries = agent.reads_for(o)
        return {q: self.store.near(db, q.x, q.y, q.r, k=o.k) for q in queries} if db else {}

    def _decision(self, o: Observation, reads: Reads) -> Decision | None:
        method = self.methods.get(o.robot)
        if method is None or o.robot not in self._live:
            return None
        ahead = self.agents[o.robot].preview(o)
        if ahead is None:
            return None
        tr, s = ahead
        if tr.start_trackout or (self.level == "cycle" and tr.new == "track_out"):
            return Decision(o.robot, method.offer(s, reads))
        return None

    def _step(self, o: Observation, reads: Reads, pause: Pause) -> Command:
        agent = self.agents[o.robot]
        out = agent.step(o, dict(reads))
        if out.writes is not None and agent.db is not None:
            self.store.write(agent.db, out.writes)
        self._collect(out.events, pause)
        return out.command

    def _collect(self, events: Iterable[object], pause: Pause) -> None:
        for e in events:
            if isinstance(e, TrackOutRecord):
                e = with_source_distances(e, self.started.source)
                self.records.append(e)
                if e.robot in self.methods:
                    r = reward(e.outcome, e.t_l, self.lambda_cycles)
                    pause.rewards[e.robot] = pause.rewards.get(e.robot, 0.0) + r
