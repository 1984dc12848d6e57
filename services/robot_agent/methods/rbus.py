"""rBUS (Eq. 9): BUS with the sign of the bias reversed, turning towards the departing plume."""

from __future__ import annotations

from typing import ClassVar

from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.methods.bus import Bus


class RBus(Bus):
    family: ClassVar[Family] = BUILTIN_FAMILIES["rbus"]
    reverse: ClassVar[bool] = True
