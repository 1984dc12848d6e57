"""The events a robot agent publishes: behaviour changes and Track-Out records (design §5).

Positions are clipped into the arena plus a margin, the bounds the protocol accepts (a robot's
dead-reckoned pose may stray a little outside).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.base import ARENA_X_M, ARENA_Y_M, Point
from protocol.messages import Behaviour, BehaviourEvent, Observation, TrackOutRecord
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending

Event = BehaviourEvent | TrackOutRecord
_EVENT_MARGIN_M = 0.45  # event positions are clipped into the arena plus this (protocol bounds)


def point(x: float, y: float) -> Point:
    m = _EVENT_MARGIN_M
    return Point(x=min(max(x, -m), ARENA_X_M + m), y=min(max(y, -m), ARENA_Y_M + m))


@dataclass(frozen=True, slots=True)
class TrackOutStart:
    """The agent's own note of a Track-Out under way (the method keeps its plan)."""

    index: int
    k_start: int
    sx: float
    sy: float
    psi_l: float


def trackout_record(
    run: str,
    robot: int,
    method: str,
    to: TrackOutStart,
    k_end: int,
    end_xy: tuple[float, float],
    outcome: Outcome,
    t_l: int,
    e: Ending,
) -> TrackOutRecord:
    ex, ey = end_xy
    return TrackOutRecord(
        run=run,
        robot=robot,
        index=to.index,
        method=method,
        k_start=to.k_start,
        k_end=k_end,
        outcome=outcome,
        t_l=t_l,
        bias_rad=e.bias_rad,
        branch=e.branch,
        sign_flips=e.sign_flips,
        start=point(to.sx, to.sy),
        end=point(ex, ey),
        psi_l_rad=to.psi_l,
        n_nearby=e.n_nearby,
        q_chosen=e.q_chosen,
        stored=e.stored,
    )


def behaviour_event(
    run: str,
    robot: int,
    obs: Observation,
    old: Behaviour,
    new: Behaviour,
    xy: tuple[float, float],
    t_l: int,
) -> BehaviourEvent:
    pt = point(*xy)
    return BehaviourEvent(
        run=run, robot=robot, k=obs.k, t_s=obs.t_s, old=old, new=new, x=pt.x, y=pt.y, t_l=t_l
    )
