"""What a robot knows at a Track-Out decision, as one vector, and what an action means.

One builder, ``observation``, serves the environments (services/research/trackout_env.py and
fleet_env.py) and the policy methods a trained policy runs as (``policy_method``), so a policy
sees in ``cpt campaign``, in process or over the bus, exactly what it saw in training
(docs/research_api.md). Everything in it comes from the agent's ``Situation``
(docs/robot_agent.md) and, for a method that reads a database, the VTs within d_th of the
robot summarised by Eq. 6:

    index            entry                                                     unit
    0, 1             x, y: own position                                         m
    2, 3             cos theta, sin theta: own heading
    4, 5             cos psi_L, sin psi_L: averaged wind direction at the loss  (downwind)
    6, 7             u, v of the averaged wind at the loss                      m/s
    8, 9             u, v of the averaged wind now                              m/s
    10, 11           x - x_L, y - y_L: offset from the last detection           m
    12               T_L times cycle_s: time since the loss                     s
    13               k times cycle_s: time since the run began                  s
    14 .. 14+H-1     detection history: 1 if the plume was detected at k-1-j    (H = 16)
    then M entries   Eq. 6 Q per action over the VTs near the robot (0: none)
    then M entries   VTs associated with each action (Eq. 6 sectors)
    last             VTs within d_th of the robot

An action is the bias of Eq. 5: an index i into ``vtf.action_biases`` (discrete), or a number in
[-1, 1] scaled by beta_bar (continuous). The heading is theta = psi_L + pi + beta (design §3.4).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from services.robot_agent import vtf
from services.robot_agent.methods.base import Situation
from services.robot_agent.params import AgentParams
from services.vt_store.types import VT

HISTORY_CYCLES = 16  # H: cycles of detection history in an observation
_BASE = 14  # entries before the detection history
Obs = npt.NDArray[np.float32]


def observation_size(n_actions: int) -> int:
    return _BASE + HISTORY_CYCLES + 2 * n_actions + 1


@functools.cache
def observation_bounds(params: AgentParams) -> tuple[Obs, Obs]:
    """Finite bounds of every entry (for a Box space): generous where physics sets none."""
    m = params.n_actions
    reach_m, wind_m_s, time_s, q_max = 1e3, 50.0, 86_400.0, 1e3
    low = np.array(
        [-reach_m, -reach_m, -1, -1, -1, -1, -wind_m_s, -wind_m_s, -wind_m_s, -wind_m_s]
        + [-reach_m, -reach_m, 0.0, 0.0]
        + [0.0] * HISTORY_CYCLES
        + [-q_max] * m
        + [0.0] * (m + 1),
        dtype=np.float32,
    )
    high = np.array(
        [reach_m, reach_m, 1, 1, 1, 1, wind_m_s, wind_m_s, wind_m_s, wind_m_s]
        + [reach_m, reach_m, time_s, time_s]
        + [1.0] * HISTORY_CYCLES
        + [q_max] * m
        + [float(params.fifo_n)] * (m + 1),
        dtype=np.float32,
    )
    low.flags.writeable = high.flags.writeable = False  # cached: shared by every caller
    return low, high


def observation(s: Situation, params: AgentParams, near: Sequence[VT] | None) -> Obs:
    """The observation at situation ``s``; ``near``: the VTs within d_th of the robot, or None
    when the method reads no database (the Eq. 6 part is then all zeros)."""
    m = params.n_actions
    out = np.zeros(observation_size(m), dtype=np.float32)
    out[:_BASE] = (
        s.x,
        s.y,
        math.cos(s.theta),
        math.sin(s.theta),
        math.cos(s.psi_l),
        math.sin(s.psi_l),
        s.wind_l_u_m_s,
        s.wind_l_v_m_s,
        s.wind_u_m_s,
        s.wind_v_m_s,
        s.x - s.x_l,
        s.y - s.y_l,
        s.t_l * params.cycle_s,
        s.k * params.cycle_s,
    )
    for k_det in s.detections:
        j = s.k - 1 - k_det
        if 0 <= j < HISTORY_CYCLES:
            out[_BASE + j] = 1.0
    if near:
        # Eq. 6 at s with the loss's wind as reference, as VTF's decision reads it.
        est = vtf.estimate(near, s.x, s.y, s.psi_l, params)
        q0 = _BASE + HISTORY_CYCLES
        out[q0 : q0 + m] = est.q
        out[q0 + m : q0 + 2 * m] = est.counts
        out[q0 + 2 * m] = est.n_nearby
    low, high = observation_bounds(params)
    return np.clip(out, low, high)  # the bounds are generous: a clip is a no-op in a real run


def bias_of(action: object, params: AgentParams) -> float:
    """The bias beta (rad) an action stands for: an integer picks Eq. 5's beta_i; a float (or a
    one-element float array) in [-1, 1] is a continuous fraction of beta_bar (clipped)."""
    arr = np.asarray(action)
    if arr.size != 1:
        raise ValueError(f"an action is one number, got shape {arr.shape}")
    value = arr.reshape(()).item()
    if isinstance(value, bool):
        raise ValueError("an action is an index or a number in [-1, 1], not a bool")
    if isinstance(value, int):
        biases = vtf.action_biases(params.n_actions, params.beta_bar_rad)
        if not 0 <= value < len(biases):
            raise ValueError(f"action index {value} is not in 0..{len(biases) - 1}")
        return biases[value]
    frac = float(value)
    if not math.isfinite(frac):
        raise ValueError(f"action {frac} is not finite")
    return max(-1.0, min(1.0, frac)) * params.beta_bar_rad
