"""vtf-frozen and cvtf-frozen (design §6.4): VTF and cVTF with learning frozen.

The same decisions as VTF and cVTF (Eq. 6 over what the database holds, the gate, epsilon-greedy,
the same generator), but the end of a Track-Out writes nothing: no new VT, no Eq. 7 delta. The
database therefore stays as it started (empty in a fresh run and along a fleet-memory sequence),
so any gain of VTF over its frozen form along a sequence is what it learned.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from protocol.methods import Family
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending, Reads, Situation
from services.robot_agent.methods.cvtf import Cvtf
from services.robot_agent.methods.vtf import Vtf


class VtfFrozen(Vtf):
    family: ClassVar[Family] = Family(learns=True)

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        ending = super().end(s, outcome, t_l_reached, reads)
        return dataclasses.replace(ending, writes=None, stored=False)


class CvtfFrozen(Cvtf):
    family: ClassVar[Family] = Family(learns=True, shares_db=True)

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        ending = super().end(s, outcome, t_l_reached, reads)
        return dataclasses.replace(ending, writes=None, stored=False)
