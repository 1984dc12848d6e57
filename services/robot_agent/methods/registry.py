"""The Track-Out methods by name: the built-in ones and the plug-ins (entry point group
``cpt_vtf.methods``), used by both wirings through ``Agent`` (docs/robot_agent.md).

A plug-in's entry point names a ``TrackOutMethod`` subclass, e.g. in its ``pyproject.toml``::

    [project.entry-points."cpt_vtf.methods"]
    upwind = "my_package.upwind:Upwind"

Its family travels with the class (``Upwind.family``), so the world simulator learns from the same
entry point whether the run needs a shared database (``protocol.methods.family_of``).
"""

from __future__ import annotations

from protocol.methods import (
    BUILTIN_FAMILIES,
    BuiltinMethod,
    Family,
    RegistryError,
    UnknownMethod,
    load_plugin,
)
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


def check_builtin_classes(
    classes: dict[BuiltinMethod, type[TrackOutMethod]],
    families: dict[BuiltinMethod, Family],
) -> None:
    """Every built-in name has its class, declaring the family ``protocol.methods`` gives it.

    Raised, not asserted: ``python -O`` strips asserts and a drifted table would then run a
    method with the wrong store wiring (docs/robot_agent.md)."""
    if set(classes) != set(families):
        raise RegistryError(
            f"built-in methods without a class: {sorted(set(families) - set(classes))}; "
            f"classes without a built-in name: {sorted(set(classes) - set(families))}"
        )
    for name, cls in classes.items():
        if cls.family != families[name]:
            raise RegistryError(
                f"{cls.__name__}.family is {cls.family}, but {name!r} is {families[name]}"
            )


check_builtin_classes(BUILTIN, BUILTIN_FAMILIES)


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
