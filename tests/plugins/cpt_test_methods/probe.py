"""``probe``: a learning, database-sharing plug-in that exercises the whole method interface.

Start: read the VTs near s, turn by +-20 deg (sign from the robot's generator) off upwind of
psi_L, or follow the newest nearby trail's direction if there is one. End: read near s' and, on
a success, store the trail with Q = r. The record carries what it read (``n_nearby`` at the start,
``q_chosen`` = VTs read at the end), so a wiring that gives a plug-in no store, a private store
instead of the shared one, or reads out of step, shows in the records.
"""

from __future__ import annotations

import math
from typing import ClassVar

from protocol.methods import Family
from services.robot_agent.methods import Ending, MethodSetup, Reads, Situation, TrackOutMethod
from services.vt_store.types import Insert, NearQuery, WriteBatch, vt_id


class Probe(TrackOutMethod):
    family: ClassVar[Family] = Family(learns=True, shares_db=True)

    def __init__(self, setup: MethodSetup) -> None:
        super().__init__(setup)
        self.start_xy = (0.0, 0.0)
        self.heading_rad = 0.0
        self.n_start = 0

    def _near(self, s: Situation) -> NearQuery:
        return NearQuery(s.x, s.y, self.params.d_th_m)

    def reads_at_start(self, s: Situation) -> list[NearQuery]:
        return [self._near(s)]

    def start(self, s: Situation, reads: Reads) -> None:
        near = reads[self._near(s)]
        self.n_start = len(near)
        self.start_xy = (s.x, s.y)
        if near:
            vt = max(near, key=lambda v: v.id)
            self.heading_rad = math.atan2(vt.ey - vt.sy, vt.ex - vt.sx)
        else:
            sign = 1.0 if self.setup.rng.random() < 0.5 else -1.0
            self.heading_rad = s.psi_l + math.pi + sign * math.radians(20.0)

    def heading(self, s: Situation) -> float:
        return self.heading_rad

    def reads_at_end(self, s: Situation) -> list[NearQuery]:
        return [self._near(s)]

    def end(self, s: Situation, outcome: str, t_l_reached: int, reads: Reads) -> Ending:
        n_end = len(reads.get(self._near(s), [])) if outcome != "cut" else 0
        writes = None
        if outcome == "success":
            q = float(self.params.lambda_cycles - t_l_reached)
            sx, sy = self.start_xy
            vid = vt_id(s.k, self.setup.robot, self.setup.actor)
            writes = WriteBatch(
                k=s.k, actor=self.setup.actor, inserts=[Insert(vid, sx, sy, s.x, s.y, q)], deltas=[]
            )
        return Ending(
            bias_rad=0.0,
            branch="fixed",
            n_nearby=self.n_start,
            q_chosen=float(n_end),
            stored=writes is not None,
            writes=writes,
        )
