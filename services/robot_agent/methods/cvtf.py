"""cVTF (paper Section 3.2): VTF over the run's shared database, so robots learn from each
other's trails (``family.shares_db``; the end reads the start's VTs again, see ``Vtf``)."""

from __future__ import annotations

from typing import ClassVar

from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.methods.vtf import Vtf


class Cvtf(Vtf):
    family: ClassVar[Family] = BUILTIN_FAMILIES["cvtf"]
