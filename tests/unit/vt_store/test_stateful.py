"""A RuleBasedStateMachine: the in-process store against a plain sequential model of design §3.5."""

from __future__ import annotations

import math

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import Bundle, RuleBasedStateMachine, invariant, precondition, rule

from services.vt_store import Delta, InprocStore, Insert, VTId, WriteBatch, vt_id

ACTORS = ("r0", "r1", "r2")
CAPACITY = 5


class StoreVsModel(RuleBasedStateMachine):
    ids = Bundle("ids")

    def __init__(self) -> None:
        super().__init__()
        self.store = InprocStore(capacity=CAPACITY)
        self.k = 0
        self.wrote: set[str] = set()  # actors that wrote in cycle k (one batch per cycle)
        # The model: every write as (cycle, actor, inserts, deltas), nothing merged.
        self.log: list[tuple[int, str, list[Insert], list[Delta]]] = []

    def model_window(self, k: int) -> dict[VTId, float]:
        """The N newest VTs written before cycle k, each with q0 plus every delta before k."""
        inserts = {i.id: i for (kw, _, ins, _) in self.log if kw < k for i in ins}
        window = sorted(inserts)[-CAPACITY:]
        per_actor: dict[tuple[VTId, str], float] = {}
        for kw, actor, _, deltas in self.log:
            if kw < k:
                for d in deltas:
                    per_actor[(d.id, actor)] = per_actor.get((d.id, actor), 0.0) + d.dq
        return {
            i: inserts[i].q0 + math.fsum(p for (j, _), p in per_actor.items() if j == i)
            for i in window
        }

    @precondition(lambda self: len(self.wrote) < len(ACTORS))
    @rule(
        target=ids,
        robot=st.integers(0, len(ACTORS) - 1),
        x=st.floats(0, 7),
        y=st.floats(0, 5),
        q0=st.floats(0, 18),
    )
    def insert(self, robot: int, x: float, y: float, q0: float) -> VTId:
        actor = ACTORS[robot]
        if actor in self.wrote:
            robot = next(i for i, a in enumerate(ACTORS) if a not in self.wrote)
            actor = ACTORS[robot]
        ins = Insert(vt_id(self.k, robot, actor), x, y, x + 0.3, y, q0)
        self.store.write("db", WriteBatch(k=self.k, actor=actor, inserts=[ins]))
        self.log.append((self.k, actor, [ins], []))
        self.wrote.add(actor)
        return ins.id

    @rule(
        actor=st.sampled_from(ACTORS),
        vts=st.lists(ids, min_size=1, max_size=3),
        dq=st.floats(-3, 3),
    )
    def update(self, actor: str, vts: list[VTId], dq: float) -> None:
        deltas = [Delta(t, dq * (n + 1)) for n, t in enumerate(vts)]
        self.store.write("db", WriteBatch(k=self.k, actor=actor, deltas=deltas))
        self.log.append((self.k, actor, [], deltas))

    @rule(steps=st.integers(1, 3))
    def next_cycle(self, steps: int) -> None:
        self.k += steps
        self.wrote.clear()

    @rule(x=st.floats(0, 7), y=st.floats(0, 5), r=st.floats(0, 9))
    def read(self, x: float, y: float, r: float) -> None:
        got = self.store.near("db", x, y, r, k=self.k)
        model = self.model_window(self.k)
        # The index's own test, squared (spatial.py): hypot differs where a square underflows,
        # as Hypothesis found with a VT at y = 5e-324 read at y = 0 with r = 0.
        want = [i for i in model if (i_x(self, i) - x) ** 2 + (i_y(self, i) - y) ** 2 <= r * r]
        assert [v.id for v in got] == sorted(want)
        for v in got:
            assert v.q == model[v.id]

    @invariant()
    def everything_written_is_in_the_canonical_state(self) -> None:
        canonical = {v.id: v.q for v in self.store.dump("db")} if self.log else {}
        model = self.model_window(self.k + 10**6)
        assert set(canonical) == set(model)
        for i, q in canonical.items():
            assert q == model[i]


def _insert_of(m: StoreVsModel, i: VTId) -> Insert:
    return next(ins for (_, _, inss, _) in m.log for ins in inss if ins.id == i)


def i_x(m: StoreVsModel, i: VTId) -> float:
    return _insert_of(m, i).sx


def i_y(m: StoreVsModel, i: VTId) -> float:
    return _insert_of(m, i).sy


StoreVsModel.TestCase.settings = settings(max_examples=60, stateful_step_count=40, deadline=None)
TestStoreVsModel = StoreVsModel.TestCase
