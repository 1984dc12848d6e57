"""Track-Out methods as plug-ins: the interface (``base``), one module per built-in method and the
registry by name (``registry``) that both wirings use through ``Agent`` (docs/robot_agent.md).

Names and families are declared in ``protocol.methods``; third-party methods register under the
entry point group ``cpt_vtf.methods``.
"""

from services.robot_agent.methods.base import (
    Ending,
    MethodSetup,
    Reads,
    RecordBranch,
    Situation,
    TrackOutMethod,
)
from services.robot_agent.methods.registry import create, method_class

__all__ = [
    "Ending",
    "MethodSetup",
    "Reads",
    "RecordBranch",
    "Situation",
    "TrackOutMethod",
    "create",
    "method_class",
]
