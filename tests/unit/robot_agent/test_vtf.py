"""VTF (design §3.5): Eq. 5 actions, sector association, Eq. 6 LWA, policy improvement and evaluation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.robot_agent import vtf
from services.robot_agent.angles import wrap
from services.robot_agent.params import AgentParams
from services.vt_store.types import VT, VTId

P = AgentParams()
STEP = math.radians(180 / 7)  # 2 * 90 / (8 - 1)


def trail(
    i: int, sx: float, sy: float, bias_deg: float, q: float, psi: float = 0.0, length=0.3
) -> VT:
    """A VT from (sx, sy) whose end lies ``length`` along psi + pi + bias."""
    a = psi + math.pi + math.radians(bias_deg)
    return VT(VTId(i, "r0"), sx, sy, sx + length * math.cos(a), sy + length * math.sin(a), q)


def test_eq5_action_set_for_m8() -> None:
    biases = [math.degrees(b) for b in vtf.action_biases(8, math.pi / 2)]
    expected = [90.0, 64.2857, 38.5714, 12.8571, -12.8571, -38.5714, -64.2857, -90.0]
    assert biases == pytest.approx(expected, abs=1e-4)
    assert 0.0 not in biases  # M even: no action straight upwind


def test_every_action_heads_into_the_upwind_half_plane() -> None:
    for b in vtf.action_biases(8, math.pi / 2):
        theta = vtf.heading(0.3, b)
        assert abs(wrap(theta - (0.3 + math.pi))) <= math.pi / 2 + 1e-12


@pytest.mark.parametrize(
    ("bias_deg", "sector"),
    [(90, 0), (80, 0), (70, 1), (20, 3), (1, 3), (-5, 4), (-95, 7), (110, None), (-105, None)],
)
def test_sector_association(bias_deg: float, sector: int | None) -> None:
    vt = trail(1, 3.0, 2.5, bias_deg, 1.0, psi=0.4)
    assert vtf.sector_of(vt.ex - vt.sx, vt.ey - vt.sy, 0.4, P) == sector


def test_sector_radius_is_lambda_vmax_cycle() -> None:
    assert P.sector_radius_m == pytest.approx(18 * 0.15 * 0.5)
    assert vtf.sector_of(-1.34, 0.0, 0.0, P) == 3 or vtf.sector_of(-1.34, 0.0, 0.0, P) == 4
    assert vtf.sector_of(-1.36, 0.01, 0.0, P) is None
    assert vtf.sector_of(0.0, 0.0, 0.0, P) is None  # a trail that did not move has no direction


def hand_db() -> list[VT]:
    return [
        trail(1, 3.1, 2.5, 12.857, 10.0),  # A: d = 0.1, action 3
        trail(2, 3.0, 2.8, 12.857, 4.0),  # B: d = 0.3, action 3
        trail(3, 2.8, 2.5, -12.857, 6.0),  # C: d = 0.2, action 4
        trail(4, 3.5, 2.5, 12.857, 100.0),  # D: d = 0.5 > d_th: not nearby
        trail(5, 3.0, 2.4, 180.0, 50.0),  # E: d = 0.1, ends downwind: in no sector
        trail(6, 2.4, 2.6, 38.571, 8.0),  # F: far from s, near s'; action 2
    ]


def test_eq6_weights_and_association_on_a_hand_built_set() -> None:
    est = vtf.estimate(hand_db(), 3.0, 2.5, 0.0, P)
    assert est.n_nearby == 4  # A, B, C, E
    assert est.n_associated == 3
    ids3 = [m[0].order for m in est.members(3)]
    w3 = [m[1] for m in est.members(3)]
    assert ids3 == [1, 2]
    # K = 1/(1+d): 1/1.1 and 1/1.3, normalised: 1.3/2.4 and 1.1/2.4
    assert w3 == pytest.approx([1.3 / 2.4, 1.1 / 2.4])
    assert est.q[3] == pytest.approx((10 * 1.3 + 4 * 1.1) / 2.4)  # 7.25
    assert est.q[4] == pytest.approx(6.0)
    assert [est.q[i] for i in (0, 1, 2, 5, 6, 7)] == [0.0] * 6


def test_query_apex_judges_ends_from_s() -> None:
    vt = VT(VTId(1, "r0"), 3.4, 2.5, 3.1, 2.55, 5.0)  # own direction ~ 170 deg: bias -9.5 deg
    start = vtf.estimate([vt], 3.0, 2.5, 0.0, P)
    query = vtf.estimate([vt], 3.0, 2.5, 0.0, dataclasses.replace(P, sector_apex="query"))
    assert list(start.counts) == [0, 0, 0, 0, 1, 0, 0, 0]
    assert query.n_associated == 0  # seen from s the end lies downwind


def test_full_policy_improvement_and_evaluation_by_hand() -> None:
    params = dataclasses.replace(P, epsilon=0.0, min_nearby=2)
    db = hand_db()
    decision = vtf.decide(vtf.estimate(db, 3.0, 2.5, 0.0, params), params, np.random.default_rng(0))
    assert decision.branch == "greedy"
    assert decision.action == 3  # Q = 7.25 beats 6
    assert math.degrees(decision.bias_rad) == pytest.approx(12.857, abs=1e-3)
    assert decision.q == pytest.approx(7.25)
    # The Track-Out succeeds at T_L = 8 at s' = (2.5, 2.6), wind unchanged.
    reward = 18 - 8
    est_next = vtf.estimate(db, 2.5, 2.6, 0.0, params)
    assert est_next.n_nearby == 2  # C and F
    max_next = vtf.max_q(est_next, params)
    assert max_next == pytest.approx(8.0)  # F (weight 1) on action 2
    fresh = {vt.id: vt.q for vt in db}
    q_new, deltas = vtf.evaluate(decision, reward, max_next, fresh, params)
    target = 10 + 0.9 * 8  # 17.2
    assert q_new == pytest.approx(7.25 + 0.5 * (target - 7.25))  # Eq. 3: 12.225
    assert q_new == pytest.approx(12.225)
    by_id = {d.id.order: d.dq for d in deltas}
    assert by_id == pytest.approx(
        {1: 1.3 / 2.4 * 0.5 * (17.2 - 10), 2: 1.1 / 2.4 * 0.5 * (17.2 - 4)}
    )
    assert by_id[1] == pytest.approx(1.95)
    assert by_id[2] == pytest.approx(3.025)


def test_eq7_uses_the_q_read_at_the_end_and_skips_evicted() -> None:
    params = dataclasses.replace(P, epsilon=0.0, min_nearby=2)
    decision = vtf.decide(
        vtf.estimate(hand_db(), 3.0, 2.5, 0.0, params), params, np.random.default_rng(0)
    )
    fresh = {VTId(1, "r0"): 12.0}  # A moved by another robot; B evicted
    _, deltas = vtf.evaluate(decision, 0.0, 0.0, fresh, params)
    assert [(d.id.order, d.dq) for d in deltas] == [(1, pytest.approx(1.3 / 2.4 * 0.5 * (0 - 12)))]


def test_gate_not_met_is_the_random_branch_and_q_is_r() -> None:
    decision = vtf.decide(vtf.estimate(hand_db(), 3.0, 2.5, 0.0, P), P, np.random.default_rng(1))
    assert decision.branch == "random"  # 4 nearby < M = 8
    q_new, deltas = vtf.evaluate(decision, 7.0, 99.0, None, P)
    assert (q_new, deltas) == (7.0, [])
    assert vtf.max_q(vtf.estimate(hand_db(), 3.0, 2.5, 0.0, P), P) == 0.0


def test_nearby_but_none_associated_gates_on_what_min_nearby_counts() -> None:
    only_downwind = [trail(1, 3.0, 2.5, 180.0, 5.0)]
    # vtf counts nearby VTs (design §3.5): the gate is met, every Q is 0, the tie-break is greedy.
    by_nearby = dataclasses.replace(P, min_nearby=1, epsilon=0.0, gate_on="nearby")
    est = vtf.estimate(only_downwind, 3.0, 2.5, 0.0, by_nearby)
    assert est.q == (0.0,) * by_nearby.n_actions
    assert vtf.decide(est, by_nearby, np.random.default_rng(0)).branch == "greedy"
    # vtf+ counts associated VTs (design §3.7): none is associated, so the random branch.
    by_assoc = dataclasses.replace(by_nearby, gate_on="associated")
    est = vtf.estimate(only_downwind, 3.0, 2.5, 0.0, by_assoc)
    assert vtf.decide(est, by_assoc, np.random.default_rng(0)).branch == "random"


def test_vtf_plus_gates_on_associated_vts_by_default() -> None:
    from services.robot_agent.params import AgentParams

    plus = AgentParams.from_params({}, "vtf+")
    assert (plus.min_nearby, plus.gate_on) == (1, "associated")
    plain = AgentParams.from_params({}, "cvtf")
    assert (plain.min_nearby, plain.gate_on) == (8, "nearby")


def test_epsilon_one_explores() -> None:
    params = dataclasses.replace(P, epsilon=1.0, min_nearby=2)
    d = vtf.decide(vtf.estimate(hand_db(), 3.0, 2.5, 0.0, params), params, np.random.default_rng(3))
    assert d.branch == "explore"


def test_ties_are_broken_at_random() -> None:
    params = dataclasses.replace(P, epsilon=0.0, min_nearby=1)
    db = [trail(1, 3.0, 2.5, 64.29, 5.0), trail(2, 3.0, 2.5, -64.29, 5.0)]
    chosen = {
        vtf.decide(vtf.estimate(db, 3.0, 2.5, 0.0, params), params, np.random.default_rng(s)).action
        for s in range(40)
    }
    assert chosen == {1, 6}


vts = st.lists(
    st.builds(
        lambda i, sx, sy, ex, ey, q: VT(VTId(i, "r1"), sx, sy, ex, ey, q),
        st.integers(0, 10**6),
        st.floats(2.5, 3.5),
        st.floats(2.0, 3.0),
        st.floats(1.0, 5.0),
        st.floats(0.5, 4.5),
        st.floats(-5.0, 20.0),
    ),
    max_size=80,
)


@settings(max_examples=200, deadline=None)
@given(
    db=vts,
    psi=st.floats(-4.0, 4.0),
    seed=st.integers(0, 2**32 - 1),
    eps=st.sampled_from([0.0, 0.01, 0.5]),
    gate=st.integers(1, 8),
    apex=st.sampled_from(["start", "query"]),
)
def test_vtf_heading_never_points_downwind(
    db: list[VT], psi: float, seed: int, eps: float, gate: int, apex: str
) -> None:
    params = dataclasses.replace(P, epsilon=eps, min_nearby=gate, sector_apex=apex)  # type: ignore[arg-type]
    d = vtf.decide(vtf.estimate(db, 3.0, 2.5, psi, params), params, np.random.default_rng(seed))
    theta = vtf.heading(psi, d.bias_rad)
    # the heading's component along the downwind direction psi is never positive
    assert math.cos(theta - psi) <= 1e-9


@settings(max_examples=100, deadline=None)
@given(db=vts, psi=st.floats(-4.0, 4.0), apex=st.sampled_from(["start", "query"]))
def test_vector_path_equals_the_loop(db: list[VT], psi: float, apex: str) -> None:
    params = dataclasses.replace(P, sector_apex=apex)  # type: ignore[arg-type]
    many = db * (1 + vtf._VECTOR_MIN // max(1, len(db)))
    vec = vtf.estimate(many, 3.0, 2.5, psi, params)
    # the plain loop over chunks too small for the vector path, merged by hand
    size = vtf._VECTOR_MIN - 1
    parts = [
        vtf.estimate(many[i : i + size], 3.0, 2.5, psi, params) for i in range(0, len(many), size)
    ]
    assert vec.n_nearby == sum(p.n_nearby for p in parts)
    assert list(vec.counts) == [sum(p.counts[i] for p in parts) for i in range(8)]
    for i in range(8):
        loop_ids = sorted((vid, q) for p in parts for vid, _, q in p.members(i))
        assert sorted((vid, q) for vid, _, q in vec.members(i)) == loop_ids
        weights = [w for _, w, _ in vec.members(i)]
        assert sum(weights) == pytest.approx(1.0 if vec.counts[i] else 0.0)
        if vec.counts[i]:
            assert vec.q[i] == pytest.approx(sum(w * q for _, w, q in vec.members(i)), abs=1e-9)
        else:
            assert vec.q[i] == 0.0
