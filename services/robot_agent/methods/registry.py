"""The Track-Out methods by name: the built-in ones and the plug-ins (entry point group
``cpt_vtf.methods``), used by both wirings through ``Agent`` (docs/robot_agent.md).

A plug-in's entry point names a ``TrackOutMethod`` subclass, e.g. in its ``pyproject.toml``::

    [project.entry-points."cpt_vtf.methods"]
    upwind = "my_package.upwind:Upwind"

Its family travels with the class (``Upwind.family``), so the world simulator learns from the same
entry point whether the run needs a shared database (``protocol.methods.family_of``).
"""

from __future__ import annotations

from protocol.methods import BUILTIN_FAMILIES, BuiltinMethod, UnknownMethod, load_plugin
from services.robot_agent.methods.base import MethodSetup, TrackOutMethod
from services.robot_agent.methods.bus import Bus
from services.robot_agent.methods.cvtf import Cvtf
from services.robot_agent.methods.cvtf_plus import CvtfPlus
from services.robot_agent.methods.rbus import RBus
from services.robot_agent.methods.stay import Stay
from services.robot_agent.methods.vtf import Vtf
from services.robot_agent.methods.vtf_plus import VtfPlus

BUILTIN: dict[BuiltinMethod, type[TrackOutMethod]] = {
    "bus": Bus,
    "rbus": RBus,
    "vtf": Vtf,
    "cvtf": Cvtf,
    "stay": Stay,
    "vtf+": VtfPlus,
    "cvtf+": CvtfPlus,
}
_BY_NAME: dict[str, type[TrackOutMethod]] = {str(m): c for m, c in BUILTIN.items()}
assert set(BUILTIN) == set(BUILTIN_FAMILIES), "every built-in name has its module"
assert all(cls.family == BUILTIN_FAMILIES[m] for m, cls in BUILTIN.items())


def method_class(name: str) -> type[TrackOutMethod]:
    """The class of method ``name``; ``UnknownMethod`` (a ValueError) if there is none."""
    builtin = _BY_NAME.get(name)
    if builtin is not None:
        return builtin
    obj = load_plugin(name)
    if not (isinstance(obj, type) and issubclass(obj, TrackOutMethod)):
        raise UnknownMethod(f"plug-in method {name!r} is not a TrackOutMethod subclass: {obj!r}")
    return obj


def create(name: str, setup: MethodSetup) -> TrackOutMethod:
    """A fresh instance of method ``name`` for one robot and run."""
    return method_class(name)(setup)
