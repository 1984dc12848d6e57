"""VTF: instance-based Q-learning of the Track-Out bias (paper Section 3.1, design §3.4 and 3.5).

Pure functions over the VTs the store returned:

- ``action_biases``: the discrete bias set of Eq. 5.
- ``estimate``: the LWA Q approximation of Eq. 6 at a state s with wind psi: nearby VTs (start
  within vt_radius of s, design §6.2), association of each with the action whose sector holds its end point, and
  per action the weighted mean of their Q with K(d) = 1/(1 + d), d in metres.
- ``decide``: policy improvement (Fig. 5 lines 1 to 8): the random branch when the gate is not met,
  otherwise epsilon-greedy with ties broken at random.
- ``evaluate``: policy evaluation (Fig. 5 lines 9 to 16): the new VT's Q (Eq. 3, or r on the random
  branch) and the Eq. 7 changes of the VTs associated with the chosen action, as deltas computed
  from the Q values read, so concurrent updates from several robots commute in the store.

The heading of action i is theta_i = psi_L + pi + beta_i (design §3.4), so every action points into
the upwind half-plane of psi_L. Large VT sets (a big N) go through a vectorised path that gives
the same association and weights as the plain loop (tested).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from operator import attrgetter
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from services.robot_agent.angles import wrap
from services.vt_store.types import VT, Delta, VTId

if TYPE_CHECKING:
    # Typing only: the method registry that params.py looks up imports this module.
    from services.robot_agent.params import AgentParams

Branch = Literal["greedy", "explore", "random"]
_VECTOR_MIN = 48  # below this many VTs the plain loop is faster than numpy's overhead


def action_biases(n_actions: int, beta_bar_rad: float) -> tuple[float, ...]:
    """Eq. 5: beta_i = beta_bar - 2*beta_bar/(M-1) * (i-1), i = 1..M (index 0 is i = 1)."""
    step = 2.0 * beta_bar_rad / (n_actions - 1)
    return tuple(beta_bar_rad - step * i for i in range(n_actions))


Member = tuple[VTId, float, float]  # an associated VT: (id, weight w_ij, Q as read)


@dataclass(frozen=True, slots=True)
class QEstimate:
    """Eq. 6 at one state: Q per action, and which VTs are associated with each action.

    The members of an action (VT ids with their weights) are built only for the action asked
    for (the chosen one), so a large neighbourhood costs array work, not Python objects.
    """

    q: tuple[float, ...]
    counts: tuple[int, ...]  # VTs associated with each action
    n_nearby: int
    vts: Sequence[VT] = field(compare=False, repr=False)
    groups: tuple[Sequence[int] | npt.NDArray[np.intp], ...] = field(
        compare=False, repr=False
    )  # per action: into vts
    kernel: Sequence[float] | npt.NDArray[np.float64] = field(
        compare=False, repr=False
    )  # K(d) per VT (0: no action)

    @property
    def n_associated(self) -> int:
        return sum(self.counts)

    def members(self, action: int) -> tuple[Member, ...]:
        """The VTs associated with ``action`` with their normalised weights (Eq. 6)."""
        group = [int(j) for j in self.groups[action]]
        if not group:
            return ()
        total = math.fsum(float(self.kernel[j]) for j in group)
        return tuple((self.vts[j].id, float(self.kernel[j]) / total, self.vts[j].q) for j in group)


def sector_of(dx: float, dy: float, psi_rad: float, params: AgentParams) -> int | None:
    """Index of the action whose sector holds the displacement (dx, dy) from the apex, or None.

    Sector i: axis psi + pi + beta_i, half-angle beta_bar/(M-1), radius lambda*v_max*cycle.
    """
    length = math.hypot(dx, dy)
    if length <= 0.0 or length > params.sector_radius_m:
        return None
    step = 2.0 * params.beta_bar_rad / (params.n_actions - 1)
    rel = wrap(math.atan2(dy, dx) - (psi_rad + math.pi))  # bias angle of the trail
    i = round((params.beta_bar_rad - rel) / step)
    if i < 0 or i >= params.n_actions:
        return None
    if abs(rel - (params.beta_bar_rad - step * i)) > step / 2.0 + 1e-12:
        return None
    return int(i)


def estimate(
    vts: Sequence[VT], x: float, y: float, psi_rad: float, params: AgentParams
) -> QEstimate:
    """Eq. 6 at s = (x, y) with wind direction psi (downwind)."""
    if len(vts) >= _VECTOR_MIN:
        return _estimate_vector(vts, x, y, psi_rad, params)
    groups: list[list[int]] = [[] for _ in range(params.n_actions)]
    kernel = [0.0] * len(vts)
    n_nearby = 0
    for j, vt in enumerate(vts):
        d = math.hypot(vt.sx - x, vt.sy - y)
        if d > params.vt_radius_m:
            continue
        n_nearby += 1
        if params.sector_apex == "start":
            i = sector_of(vt.ex - vt.sx, vt.ey - vt.sy, psi_rad, params)
        else:
            i = sector_of(vt.ex - x, vt.ey - y, psi_rad, params)
        if i is not None:
            kernel[j] = 1.0 / (1.0 + d)
            groups[i].append(j)
    qs = []
    for group in groups:
        total = math.fsum(kernel[j] for j in group)
        # An action with no associated VT has Q = 0, the failure reward (design §3.5).
        qs.append(math.fsum(kernel[j] / total * vts[j].q for j in group) if group else 0.0)
    return QEstimate(
        q=tuple(qs),
        counts=tuple(len(g) for g in groups),
        n_nearby=n_nearby,
        vts=vts,
        groups=tuple(groups),
        kernel=kernel,
    )


# One fromiter per field: about three times faster than building an (n, 5) array from tuples.
_FIELDS = tuple(attrgetter(f) for f in ("sx", "sy", "ex", "ey", "q"))


def _estimate_vector(
    vts: Sequence[VT], x: float, y: float, psi_rad: float, params: AgentParams
) -> QEstimate:
    """The same as the loop, as array operations (a big database: thousands of nearby VTs)."""
    m = params.n_actions
    n = len(vts)
    sx, sy, ex, ey, q = (np.fromiter(map(f, vts), dtype=np.float64, count=n) for f in _FIELDS)
    d = np.hypot(sx - x, sy - y)
    near = d <= params.vt_radius_m
    ax, ay = (sx, sy) if params.sector_apex == "start" else (x, y)
    dx = ex - ax
    dy = ey - ay
    length = np.hypot(dx, dy)
    step = 2.0 * params.beta_bar_rad / (m - 1)
    # The trail's bias angle: its direction measured from upwind (psi + pi), in (-pi, pi].
    c, s = math.cos(psi_rad + math.pi), math.sin(psi_rad + math.pi)
    rel = np.arctan2(dy * c - dx * s, dx * c + dy * s)
    idx = np.rint((params.beta_bar_rad - rel) / step)  # the nearest axis is within step / 2
    ok = near & (length > 0.0) & (length <= params.sector_radius_m)
    ok &= (idx >= 0) & (idx < m)
    kernel = np.where(ok, 1.0 / (1.0 + d), 0.0)
    act = np.where(ok, idx, 0).astype(np.intp)
    totals = np.bincount(act, weights=kernel, minlength=m)
    counts = np.bincount(act[ok], minlength=m)
    safe = np.where(totals > 0.0, totals, 1.0)
    w = kernel / safe[act]
    qs = np.where(counts > 0, np.bincount(act, weights=w * q, minlength=m), 0.0)
    where = np.flatnonzero(ok)
    order = where[np.argsort(act[where], kind="stable")]
    groups = tuple(np.split(order, np.cumsum(counts)[:-1]))
    return QEstimate(
        q=tuple(qs.tolist()),
        counts=tuple(counts.tolist()),
        n_nearby=int(near.sum()),
        vts=vts,
        groups=groups,
        kernel=kernel,
    )


def gate_met(est: QEstimate, params: AgentParams) -> bool:
    """Enough VTs for the epsilon-greedy branch (Fig. 5 line 2, design §3.5 and 3.7).

    vtf / cvtf count the VTs within vt_radius_m (default d_th) of s (design §3.5: "fewer than M
    nearby" -> random), even
    when none of them is associated with an action (then every Q is 0 and the greedy choice is a
    random tie-break, still counted as greedy); vtf+ / cvtf+ count associated VTs (design §3.7).
    """
    count = est.n_nearby if params.gate_on == "nearby" else est.n_associated
    return count >= params.min_nearby


def max_q(est: QEstimate, params: AgentParams) -> float:
    """max_a' Q(s', a') for Eq. 3 and Eq. 7; 0 where the gate is not met at s' (design §3.5)."""
    return max(est.q) if gate_met(est, params) else 0.0


@dataclass(frozen=True, slots=True)
class Decision:
    action: int  # 0-based index into action_biases
    bias_rad: float
    branch: Branch
    q: float  # Q(s, a) from Eq. 6 (0 for an action without associated VTs)
    members: tuple[Member, ...]  # VTs associated with a: (id, weight, Q read)
    n_nearby: int


def decide(est: QEstimate, params: AgentParams, rng: np.random.Generator) -> Decision:
    """Policy improvement (Fig. 5 lines 1 to 8)."""
    biases = action_biases(params.n_actions, params.beta_bar_rad)
    if not gate_met(est, params):
        i = int(rng.integers(params.n_actions))
        branch: Branch = "random"
    elif rng.random() < params.epsilon:
        i = int(rng.integers(params.n_actions))
        branch = "explore"
    else:
        best = max(est.q)
        ties = [j for j, q in enumerate(est.q) if q == best]
        i = ties[int(rng.integers(len(ties)))] if len(ties) > 1 else ties[0]
        branch = "greedy"
    return Decision(
        action=i,
        bias_rad=biases[i],
        branch=branch,
        q=est.q[i],
        members=est.members(i),
        n_nearby=est.n_nearby,
    )


def heading(psi_l_rad: float, bias_rad: float) -> float:
    """VTF heading, fixed for the Track-Out: theta = psi_L + pi + beta (design §3.4)."""
    return wrap(psi_l_rad + math.pi + bias_rad)


def evaluate(
    decision: Decision,
    reward: float,
    max_q_next: float,
    fresh_q: Mapping[VTId, float] | None,
    params: AgentParams,
) -> tuple[float, list[Delta]]:
    """Policy evaluation (Fig. 5 lines 9 to 16): (u.Q, Eq. 7 deltas).

    ``fresh_q`` holds the Q of the associated VTs as read at the end of the Track-Out (the store may
    have moved them since the decision, cVTF); a VT missing from it has been evicted and gets no
    delta. None means: use the values read at the decision.
    """
    if decision.branch == "random":
        return reward, []  # Fig. 5 line 14: u.Q = r
    target = reward + params.gamma * max_q_next
    q_new = decision.q + params.alpha * (target - decision.q)  # Eq. 3
    deltas: list[Delta] = []
    for vid, w, q_then in decision.members:
        if fresh_q is None:
            q_read = q_then
        elif vid in fresh_q:
            q_read = fresh_q[vid]
        else:
            continue
        deltas.append(Delta(id=vid, dq=w * params.alpha * (target - q_read)))  # Eq. 7
    return q_new, deltas
