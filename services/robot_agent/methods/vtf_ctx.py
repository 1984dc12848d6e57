"""vtf-ctx and cvtf-ctx (design §6.3): the context-aware learner as Track-Out methods.

At the start of a Track-Out the method reads the VTs around s, estimates Q(c, a) for the eight
biases of Eq. 5 in the context c = (s, psi_L, wind turn) with the joint kernel of
``services.robot_agent.context``, and holds the epsilon-greedy heading psi_L + pi + beta
(design §3.4) for the whole Track-Out. At a success or failure it inserts one VT: start s,
end s', Q = 1 or 0, and ``ctx = (psi_L, u, action)``. It never sends a delta: a VT's Q is one
observed reward, so sharing (cvtf-ctx) only adds inserts, which the store's CRDT never loses.

vtf-ctx keeps one database per robot, cvtf-ctx the run's shared one (``family.shares_db``); with
fleet memory (design §6.2) both outlive the run. The ``-frozen`` forms are the same methods that
never write (design §6.4's ablation): their database stays empty, so every decision is the
learner's prior, a uniformly random bias, drawn from the same generator as the learning form.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import ClassVar

from protocol.messages import ParamValue
from protocol.methods import Family
from services.robot_agent import context
from services.robot_agent.angles import wrap
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending, MethodSetup, Reads, Situation, TrackOutMethod
from services.vt_store.types import Insert, NearQuery, WriteBatch, vt_id

# The learner's own defaults where they differ from the paper's (a request may still set them):
# more exploration than VTF's 0.01, since the learner has no gate and starts from nothing, and a
# window that holds several runs of a fleet (a run of four robots writes 20 to 50 VTs).
CTX_DEFAULTS: Mapping[str, ParamValue] = {"epsilon": 0.05, "N": 1000}


class VtfCtx(TrackOutMethod):
    family: ClassVar[Family] = Family(learns=True)
    param_defaults: ClassVar[Mapping[str, ParamValue]] = CTX_DEFAULTS
    learn: ClassVar[bool] = True  # False: the frozen ablation (no writes)

    def __init__(self, setup: MethodSetup) -> None:
        super().__init__(setup)
        p = setup.params
        self.cp = dataclasses.replace(
            context.CtxParams(),
            n_actions=p.n_actions,
            beta_bar_rad=p.beta_bar_rad,
            epsilon=p.epsilon,
        )
        self.ctx: context.Context | None = None
        self.decision: context.CtxDecision | None = None
        self.heading_rad = 0.0

    def _query(self, s: Situation) -> NearQuery:
        return NearQuery(s.x, s.y, self.cp.read_radius_m)

    def reads_at_start(self, s: Situation) -> list[NearQuery]:
        return [self._query(s)]

    def start(self, s: Situation, reads: Reads) -> None:
        c = context.Context.at_start(s.x, s.y, s.psi_l, s.psi, self.cp)
        est = context.estimate(reads[self._query(s)], c, self.cp)
        self.ctx = c
        self.decision = context.decide(est, self.cp, self.setup.rng)
        self.heading_rad = wrap(s.psi_l + math.pi + self.decision.bias_rad)  # design §3.4

    def heading(self, s: Situation) -> float:
        return self.heading_rad

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        d, c = self.decision, self.ctx
        assert d is not None, "a Track-Out ends only after it started"
        assert c is not None
        writes = None
        if outcome != "cut" and self.learn:
            setup = self.setup
            vt = Insert(
                vt_id(s.k, setup.robot, setup.actor),
                c.x,
                c.y,
                s.x,
                s.y,
                context.reward(outcome == "success"),
                ctx=context.vt_context(c, d.action),
            )
            writes = WriteBatch(k=s.k, actor=setup.actor, inserts=[vt])
        self.decision = self.ctx = None
        return Ending(
            bias_rad=d.bias_rad,
            branch=d.branch,
            n_nearby=d.n_read,
            q_chosen=d.q,
            stored=writes is not None,
            writes=writes,
        )


class CvtfCtx(VtfCtx):
    family: ClassVar[Family] = Family(learns=True, shares_db=True)


class VtfCtxFrozen(VtfCtx):
    learn: ClassVar[bool] = False


class CvtfCtxFrozen(CvtfCtx):
    learn: ClassVar[bool] = False
