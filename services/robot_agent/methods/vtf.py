"""VTF (paper Section 3.1): learn the Track-Out bias from virtual trails in a private database.

At the start, the VTs within vt_radius_m (default d_th) of s give the Eq. 6 estimate and the
epsilon-greedy decision (Fig. 5 lines 1 to 8), and the heading is held for the whole Track-Out. At a success or failure,
policy evaluation (lines 9 to 16) becomes one write batch: the new VT (Eq. 3, or r on the random
branch) and the Eq. 7 deltas. The cores are in ``services.robot_agent.vtf``; the database is
whatever the family says (cVTF: the shared one, read again at the end, since other robots may
have moved the Q of the VTs the decision used).
"""

from __future__ import annotations

from typing import ClassVar

import services.robot_agent.vtf as vtf
from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending, MethodSetup, Reads, Situation, TrackOutMethod
from services.vt_store.types import Insert, NearQuery, VTId, WriteBatch, vt_id


class Vtf(TrackOutMethod):
    family: ClassVar[Family] = BUILTIN_FAMILIES["vtf"]

    def __init__(self, setup: MethodSetup) -> None:
        super().__init__(setup)
        self.decision: vtf.Decision | None = None  # of the current Track-Out
        self.start_xy = (0.0, 0.0)  # s, where it started
        self.heading_rad = 0.0

    def reads_at_start(self, s: Situation) -> list[NearQuery]:
        return [NearQuery(s.x, s.y, self.params.vt_radius_m)]

    def start(self, s: Situation, reads: Reads) -> None:
        near = reads[NearQuery(s.x, s.y, self.params.vt_radius_m)]
        est = vtf.estimate(near, s.x, s.y, s.psi_l, self.params)
        self.decision = vtf.decide(est, self.params, self.setup.rng)
        self.heading_rad = vtf.heading(s.psi_l, self.decision.bias_rad)
        self.start_xy = (s.x, s.y)

    def heading(self, s: Situation) -> float:
        return self.heading_rad

    def reads_at_end(self, s: Situation) -> list[NearQuery]:
        d = self.decision
        if d is None or d.branch == "random":
            return []
        r = self.params.vt_radius_m
        qs = [NearQuery(s.x, s.y, r)]
        # A shared database may have moved the Q of the VTs the decision used: read them again
        # for Eq. 7. A private one cannot have changed since the decision.
        if self.family.shares_db and self.start_xy != (s.x, s.y):
            qs.append(NearQuery(*self.start_xy, r))
        return qs

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        d = self.decision
        assert d is not None, "a Track-Out ends only after it started"
        writes, stored = (None, False)
        if outcome != "cut":
            writes, stored = self._learn(s, outcome == "success", t_l_reached, d, reads)
        self.decision = None
        return Ending(
            bias_rad=d.bias_rad,
            branch=d.branch,
            n_nearby=d.n_nearby,
            q_chosen=d.q,
            stored=stored,
            writes=writes,
        )

    def _learn(
        self, s: Situation, success: bool, t_l_reached: int, d: vtf.Decision, reads: Reads
    ) -> tuple[WriteBatch | None, bool]:
        """Policy evaluation (Fig. 5 lines 9 to 16) as one write batch."""
        params = self.params
        reward = float(params.lambda_cycles - t_l_reached) if success else 0.0
        max_next = 0.0
        fresh: dict[VTId, float] | None = None
        if d.branch != "random":
            qs = self.reads_at_end(s)
            est_next = vtf.estimate(reads[qs[0]], s.x, s.y, s.psi, params)
            max_next = vtf.max_q(est_next, params)
            if self.family.shares_db:
                near_s = reads[qs[1]] if len(qs) > 1 else reads[qs[0]]
                used = {vid for vid, _, _ in d.members}
                fresh = {vt.id: vt.q for vt in near_s if vt.id in used}
        q_new, deltas = vtf.evaluate(d, reward, max_next, fresh, params)
        stored = success or params.store_failures
        sx, sy = self.start_xy
        setup = self.setup
        inserts = (
            [Insert(vt_id(s.k, setup.robot, setup.actor), sx, sy, s.x, s.y, q_new)]
            if stored
            else []
        )
        if not inserts and not deltas:
            return None, False
        return WriteBatch(k=s.k, actor=setup.actor, inserts=inserts, deltas=deltas), stored
