"""The stay control: the robot stands still for the whole Track-Out (design §3.7).

It separates what a Track-Out method adds from what the behaviour machine and the wind alone
bring the plume back to the robot.
"""

from __future__ import annotations

from typing import ClassVar

from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending, Reads, Situation, TrackOutMethod


class Stay(TrackOutMethod):
    family: ClassVar[Family] = BUILTIN_FAMILIES["stay"]

    def start(self, s: Situation, reads: Reads) -> None:
        pass

    def heading(self, s: Situation) -> None:
        return None

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        return Ending(bias_rad=0.0, branch="stay")
