"""The context-aware learner's core (services/robot_agent/context.py, design §6.3)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from services.robot_agent import context as C
from services.robot_agent.vtf import action_biases
from services.vt_store.types import VT, VTId

P = C.CtxParams()


def _vt(i: int, x: float, y: float, psi_l: float, u: float, action: int, q: float) -> VT:
    return VT(VTId(i, "r0"), x, y, x + 0.2, y, q, (psi_l, u, float(action)))


def test_nothing_known_is_the_prior_and_a_random_choice() -> None:
    c = C.Context(1.0, 2.0, 0.0, 0.3)
    est = C.estimate([], c, P)
    assert est.q == (0.5,) * 8
    assert est.n_read == 0
    rng = np.random.default_rng(1)
    picks = {C.decide(est, P, rng).action for _ in range(200)}
    assert picks == set(range(8))
    assert C.decide(est, P, rng).branch == "random"


def test_vts_without_a_context_are_ignored() -> None:
    paper_vt = VT(VTId(1, "r0"), 1.0, 2.0, 1.2, 2.0, 5.0)
    assert C.estimate([paper_vt], C.Context(1.0, 2.0, 0.0, 0.0), P).n_read == 0


def test_the_action_that_paid_in_this_context_is_chosen() -> None:
    # Action 2 always re-contacted with the wind turning one way, action 5 with it turning the
    # other way; the greedy choice follows the turn.
    vts = []
    for i in range(40):
        vts.append(_vt(2 * i, 1.0, 2.0, 0.0, -0.8, 2, 1.0))
        vts.append(_vt(2 * i + 1, 1.0, 2.0, 0.0, -0.8, 5, 0.0))
        vts.append(_vt(200 + 2 * i, 1.0, 2.0, 0.0, 0.8, 5, 1.0))
        vts.append(_vt(201 + 2 * i, 1.0, 2.0, 0.0, 0.8, 2, 0.0))
    p = C.CtxParams(epsilon=0.0)
    rng = np.random.default_rng(0)
    left = C.decide(C.estimate(vts, C.Context(1.0, 2.0, 0.0, -0.8), p), p, rng)
    right = C.decide(C.estimate(vts, C.Context(1.0, 2.0, 0.0, 0.8), p), p, rng)
    assert (left.action, left.branch) == (2, "greedy")
    assert (right.action, right.branch) == (5, "greedy")


def test_neighbouring_biases_share_evidence_and_far_ones_do_not() -> None:
    vts = [_vt(i, 0.0, 0.0, 0.0, 0.0, 3, 1.0) for i in range(10)]
    est = C.estimate(vts, C.Context(0.0, 0.0, 0.0, 0.0), P)
    assert est.weight[3] > est.weight[2] > est.weight[1] > est.weight[0]
    assert est.weight[0] < 1e-3 * est.weight[3]
    assert est.q[3] > est.q[2] > 0.5


def test_evidence_fades_with_distance_in_position_psi_and_turn() -> None:
    here = C.Context(0.0, 0.0, 0.0, 0.0)
    near = C.estimate([_vt(1, 0.0, 0.0, 0.0, 0.0, 0, 1.0)], here, P).weight[0]
    for far in (
        _vt(1, 2.0, 0.0, 0.0, 0.0, 0, 1.0),
        _vt(1, 0.0, 0.0, math.radians(60), 0.0, 0, 1.0),
        _vt(1, 0.0, 0.0, 0.0, 0.6, 0, 1.0),
    ):
        assert C.estimate([far], here, P).weight[0] < 0.2 * near


@given(
    turn=st.floats(-3.0, 3.0),  # away from the wrap at +-pi, where the sign is a convention
    psi_l=st.floats(-math.pi, math.pi),
)
def test_the_squashed_turn_keeps_the_sign_and_stays_inside_minus_one_one(
    turn: float, psi_l: float
) -> None:
    c = C.Context.at_start(0.0, 0.0, psi_l, psi_l + turn, P)
    assert -1.0 <= c.u <= 1.0
    wrapped = math.atan2(math.sin(turn), math.cos(turn))
    if abs(wrapped) > 1e-6:
        assert math.copysign(1.0, c.u) == math.copysign(1.0, wrapped)


@given(st.lists(st.tuples(st.integers(0, 7), st.booleans()), max_size=30))
def test_q_is_a_probability_and_the_order_of_vts_does_not_matter(
    draws: list[tuple[int, bool]],
) -> None:
    vts = [_vt(i, 0.1 * i, 0.0, 0.0, 0.0, a, float(ok)) for i, (a, ok) in enumerate(draws)]
    c = C.Context(0.5, 0.0, 0.0, 0.0)
    est = C.estimate(vts, c, P)
    back = C.estimate(list(reversed(vts)), c, P)
    assert all(0.0 < q < 1.0 for q in est.q)
    assert np.allclose(est.q, back.q, rtol=0, atol=1e-12)


def test_a_new_vt_keeps_the_context_and_the_action() -> None:
    c = C.Context(1.0, 2.0, 0.25, -0.5)
    assert C.vt_context(c, 6) == (0.25, -0.5, 6.0)
    assert (C.reward(True), C.reward(False)) == (1.0, 0.0)
    assert len(action_biases(P.n_actions, P.beta_bar_rad)) == P.n_actions
