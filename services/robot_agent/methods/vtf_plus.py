"""vtf+ (design §3.7): VTF that takes the epsilon-greedy branch as soon as one VT is associated with
some action (``min_nearby`` 1 counted over associated VTs) unless the request sets them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from protocol.messages import ParamValue
from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.methods.vtf import Vtf

PLUS_DEFAULTS: Mapping[str, ParamValue] = {"min_nearby": 1, "gate_on": "associated"}


class VtfPlus(Vtf):
    family: ClassVar[Family] = BUILTIN_FAMILIES["vtf+"]
    param_defaults: ClassVar[Mapping[str, ParamValue]] = PLUS_DEFAULTS
