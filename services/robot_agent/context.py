"""The context-aware Track-Out learner (design §6.3): which bias pays, given where and when contact
was lost. Pure functions over the VTs the store returned; the plug-in methods ``vtf-ctx`` and
``cvtf-ctx`` (services/robot_agent/methods/vtf_ctx.py) wire them to the agent.

Why a context: in a fan-swept plume, where the plume went after it was lost depends on the phase
of the sweep at the loss, which the position alone (the paper's state) does not tell. The robot
sees the phase in the wind: psi_L, the averaged wind direction at the last detection, and the
*turn* of the wind since then, wrap(psi(k0) - psi_L) at the Track-Out's start k0 (two cycles
after the loss): the averaged wind turns with the sweep, so its sign says which way the plume
swung.

A Track-Out's context is c = (x, y, psi_L, u) with u = tanh(turn / turn_scale), a squashed turn
(the fields' turns differ in scale: a few degrees in M and N, tens in S; the squash keeps the
sign, which matters most, and saturates the rest). Each stored VT keeps its context and the
action it took (``VT.ctx = (psi_L, u, action)``) and its Q = the reward of that Track-Out:
1 for a re-contact, 0 for a failure (sr is the goal, design §6.3; every completed Track-Out is
stored, failures too, or the learner could not tell a bad action from an untried one).

Estimate (Eq. 6 with a joint kernel): for action a with bias beta_a (Eq. 5),

    W_a = sum_j K_pos(|s - s_j|) K_psi(psi_L - psi_Lj) K_u(u - u_j) K_beta(beta_a - beta_j)
    S_a = the same sum weighted by Q_j
    Q(c, a) = (1 + S_a) / (2 + W_a)

with Gaussian kernels of widths h_pos, h_psi, h_u, h_beta. K_beta shares evidence between
neighbouring biases (adjacent ones are 180/7 deg apart), so eight actions learn about as fast as
three or four. Q(c, a) is the posterior mean of a Beta(1, 1) prior updated by the kernel-weighted
counts: an untried action starts at 0.5, optimistic against the fields' sr (0.2 to 0.55), so the
greedy choice tries every action before it settles. Policy: epsilon-greedy on Q(c, a), ties at
random. No gate: the kernel weights say how much is known.

No Q is ever updated after its insert (a VT's Q is one observed reward), so the learner writes
inserts only; the store's CRDT keeps every insert of every robot (ids are unique), so no update
is lost whatever the interleaving (design §3.5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from services.robot_agent.angles import wrap
from services.robot_agent.vtf import action_biases
from services.vt_store.types import VT

CtxBranch = Literal["greedy", "explore", "random"]
CTX_FIELDS = 3  # VT.ctx = (psi_L rad, u, action index)


@dataclass(frozen=True, slots=True)
class CtxParams:
    """The learner's settings (wire names ``ctx_*``, services.robot_agent.params)."""

    n_actions: int = 8  # M of Eq. 5
    beta_bar_rad: float = math.pi / 2
    epsilon: float = 0.05  # exploration probability
    h_pos_m: float = 1.0  # kernel width in position, m
    h_psi_rad: float = math.radians(30.0)  # kernel width in psi_L
    turn_scale_rad: float = math.radians(10.0)  # u = tanh(turn / turn_scale)
    h_u: float = 0.3  # kernel width in u (dimensionless, u in (-1, 1))
    h_beta_rad: float = math.radians(20.0)  # kernel width between actions' biases
    read_radius_m: float = 2.5  # VTs read around s (K_pos(2.5 m) = 0.04 at h_pos 1 m)


@dataclass(frozen=True, slots=True)
class Context:
    x: float  # m
    y: float
    psi_l: float  # rad, downwind direction at the last detection
    u: float  # squashed wind turn since then, in (-1, 1)

    @classmethod
    def at_start(cls, x: float, y: float, psi_l: float, psi_now: float, p: CtxParams) -> Context:
        return cls(x, y, psi_l, math.tanh(wrap(psi_now - psi_l) / p.turn_scale_rad))


@dataclass(frozen=True, slots=True)
class CtxEstimate:
    q: tuple[float, ...]  # Q(c, a) per action, the posterior mean
    weight: tuple[float, ...]  # W_a: kernel-weighted evidence per action
    n_read: int  # VTs with a context among those read


@dataclass(frozen=True, slots=True)
class CtxDecision:
    action: int
    bias_rad: float
    branch: CtxBranch
    q: float
    weight: float
    n_read: int


def estimate(vts: Sequence[VT], c: Context, p: CtxParams) -> CtxEstimate:
    """Q(c, a) for every action from the VTs read (those without a context are ignored)."""
    m = p.n_actions
    usable = [v for v in vts if len(v.ctx) == CTX_FIELDS and 0 <= int(v.ctx[2]) < m]
    if not usable:
        return CtxEstimate(q=(0.5,) * m, weight=(0.0,) * m, n_read=0)
    n = len(usable)
    sx = np.fromiter((v.sx for v in usable), np.float64, n)
    sy = np.fromiter((v.sy for v in usable), np.float64, n)
    q = np.fromiter((v.q for v in usable), np.float64, n)
    psi = np.fromiter((v.ctx[0] for v in usable), np.float64, n)
    u = np.fromiter((v.ctx[1] for v in usable), np.float64, n)
    act = np.fromiter((int(v.ctx[2]) for v in usable), np.intp, n)
    dpsi = np.angle(np.exp(1j * (psi - c.psi_l)))  # wrapped into (-pi, pi]
    d2 = ((sx - c.x) ** 2 + (sy - c.y) ** 2) / p.h_pos_m**2
    d2 += (dpsi / p.h_psi_rad) ** 2 + ((u - c.u) / p.h_u) ** 2
    w = np.exp(-0.5 * d2)
    biases = np.asarray(action_biases(m, p.beta_bar_rad))
    # K_beta between every action a (rows) and every VT's action (columns).
    kb = np.exp(-0.5 * ((biases[:, None] - biases[None, act]) / p.h_beta_rad) ** 2)
    weight = kb @ w
    succ = kb @ (w * q)
    qs = (1.0 + succ) / (2.0 + weight)
    return CtxEstimate(q=tuple(qs.tolist()), weight=tuple(weight.tolist()), n_read=n)


def decide(est: CtxEstimate, p: CtxParams, rng: np.random.Generator) -> CtxDecision:
    """Epsilon-greedy on Q(c, a); "random" when nothing is known yet (no VT read)."""
    biases = action_biases(p.n_actions, p.beta_bar_rad)
    branch: CtxBranch
    if est.n_read == 0:
        i, branch = int(rng.integers(p.n_actions)), "random"
    elif rng.random() < p.epsilon:
        i, branch = int(rng.integers(p.n_actions)), "explore"
    else:
        best = max(est.q)
        ties = [j for j, v in enumerate(est.q) if v == best]
        i = ties[int(rng.integers(len(ties)))] if len(ties) > 1 else ties[0]
        branch = "greedy"
    return CtxDecision(i, biases[i], branch, est.q[i], est.weight[i], est.n_read)


def vt_context(c: Context, action: int) -> tuple[float, float, float]:
    """What a new VT keeps of its Track-Out (``VT.ctx``)."""
    return (c.psi_l, c.u, float(action))


def reward(success: bool) -> float:
    """A VT's Q: 1 for a re-contact, 0 for a failure (the learner maximises sr)."""
    return 1.0 if success else 0.0
