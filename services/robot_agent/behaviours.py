"""The behaviour machine and its T_L bookkeeping (design §3.3, paper Fig. 1 and Section 4.3).

T_L counts the cycles since the last detection (0 in a cycle with a detection).

- wait: at the start point until the first detection, then track_in.
- track_in (T_L in {0, 1, 2}): when T_L reaches 3 a Track-Out starts.
- track_out (3 <= T_L <= lambda): ends with success at the first detection; the Track-Out's length is
  the T_L that cycle would have had (T_L before it + 1, so 4..lambda), reward lambda - T_L. It ends
  with failure when T_L passes lambda (reaches lambda + 1): then reacquire, or track_in if that very
  cycle is a detection.
- reacquire (T_L > lambda): casting until a detection, then track_in.
- home: once within d_th of the source (from any behaviour but wait); a Track-Out under way ends
  there: success with a detection in that cycle, else cut.
  At the end point: done.

``advance`` is pure so that the agent can ask, before the store is read, whether this cycle starts
or ends a Track-Out (``Agent.reads_for``) and then apply the same answer in ``Agent.step``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from protocol.messages import Behaviour

Ending = Literal["success", "failure", "cut"]


@dataclass(frozen=True, slots=True)
class Transition:
    new: Behaviour
    t_l: int  # T_L in this cycle
    start_trackout: bool = False
    end_trackout: Ending | None = None
    t_l_reached: int = (
        0  # the Track-Out's length when it ends (4..lambda success, lambda+1 failure)
    )
    start_casting: bool = False


def advance(
    behaviour: Behaviour,
    t_l: int,
    detected: bool,
    at_source: bool,
    at_end: bool,
    lambda_cycles: int,
    strict: bool = False,
) -> Transition:
    """The behaviour and T_L of this cycle, given the last cycle's and this cycle's detection.

    ``strict``: the paper-literal reading of Fig. 5 (design §6.1), a re-contact counts as a
    success only while T_L < lambda; by default a detection at T_L = lambda still counts.
    """
    if behaviour == "done":
        return Transition("done", t_l)
    if behaviour == "home":
        return Transition("done" if at_end else "home", t_l)
    if behaviour == "wait":
        return Transition("track_in", 0) if detected else Transition("wait", t_l)
    t_next = 0 if detected else t_l + 1
    if at_source:
        if behaviour != "track_out":
            return Transition("home", t_next)
        # A Track-Out that reaches the source ends there. With a detection in that cycle it is
        # a re-contact like any other (success within lambda); without one it is cut (neither
        # success nor failure, left out of sr and reported apart).
        reached = t_l + 1
        ending: Ending = "cut"
        if detected:
            ending = _recontact(reached, lambda_cycles, strict)
        return Transition("home", t_next, end_trackout=ending, t_l_reached=reached)
    if behaviour == "track_in":
        if t_next >= 3:
            return Transition("track_out", t_next, start_trackout=True)
        return Transition("track_in", t_next)
    if behaviour == "track_out":
        reached = t_l + 1
        if detected:
            ending = _recontact(reached, lambda_cycles, strict)
            return Transition("track_in", 0, end_trackout=ending, t_l_reached=reached)
        if reached > lambda_cycles:
            return Transition(
                "reacquire", t_next, end_trackout="failure", t_l_reached=reached, start_casting=True
            )
        return Transition("track_out", t_next)
    # reacquire
    return Transition("track_in", 0) if detected else Transition("reacquire", t_next)


def _recontact(reached: int, lambda_cycles: int, strict: bool) -> Ending:
    """A detection ends the Track-Out: a success within the window, a failure past it."""
    ok = reached < lambda_cycles if strict else reached <= lambda_cycles
    return "success" if ok else "failure"
