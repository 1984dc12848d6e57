"""cvtf+ (design §3.7): cVTF with vtf+'s gate (``min_nearby`` 1 over associated VTs)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from protocol.messages import ParamValue
from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.methods.cvtf import Cvtf
from services.robot_agent.methods.vtf_plus import PLUS_DEFAULTS


class CvtfPlus(Cvtf):
    family: ClassVar[Family] = BUILTIN_FAMILIES["cvtf+"]
    param_defaults: ClassVar[Mapping[str, ParamValue]] = PLUS_DEFAULTS
