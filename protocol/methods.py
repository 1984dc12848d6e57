"""Track-Out method names and their families, declared once (docs/robot_agent.md).

A method's name travels in ``RunRequest.method`` and ``TrackOutRecord.method``. The built-in
names are listed here with their family; a third-party method registers under the entry point
group ``cpt_vtf.methods`` (``importlib.metadata``) and declares its family on the object the
entry point loads (a class attribute ``family: Family``). On the wire a name is only checked
against ``METHOD_NAME_PATTERN``; whoever must act on a run (the world simulator, the robot
agent, the in-process wiring) asks ``family_of`` / the agent's registry and refuses an unknown
name with ``UnknownMethod``.

The family says what the rest of the system must do for a method, so that nothing outside the
method's own module branches on its name:

- ``learns``: the method reads and writes a VT database (it gets a store; its records count in
  the greedy share, docs/contracts.md);
- ``shares_db``: that database is the run's shared one (``RunStarted.vt_db``), not a private one
  per robot (cVTF versus VTF, paper Section 3.2).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Annotated, Literal, get_args

from pydantic import Field

ENTRY_POINT_GROUP = "cpt_vtf.methods"
METHOD_NAME_PATTERN = r"^[a-z][a-z0-9+_-]{0,31}$"
MethodName = Annotated[str, Field(pattern=METHOD_NAME_PATTERN)]
"""A Track-Out method's name as messages carry it (built-in or plug-in)."""


@dataclass(frozen=True, slots=True)
class Family:
    learns: bool = False  # reads and writes a VT database
    shares_db: bool = False  # ... the run's shared one (else one private database per robot)

    def __post_init__(self) -> None:
        if self.shares_db and not self.learns:
            raise ValueError("a method that shares a database must learn")


BuiltinMethod = Literal["bus", "rbus", "vtf", "cvtf", "stay", "vtf+", "cvtf+"]
_FIXED = Family()
_PRIVATE = Family(learns=True)
_SHARED = Family(learns=True, shares_db=True)
BUILTIN_FAMILIES: dict[BuiltinMethod, Family] = {
    "bus": _FIXED,  # Eq. 1
    "rbus": _FIXED,  # Eq. 9
    "vtf": _PRIVATE,  # Section 3.1: Eq. 5, 6, 3, 7 over a private database
    "cvtf": _SHARED,  # Section 3.2: the same over the run's shared database
    "stay": _FIXED,  # control: stand still during a Track-Out
    "vtf+": _PRIVATE,  # VTF with min_nearby = 1 counted over associated VTs
    "cvtf+": _SHARED,  # cVTF likewise
}


class RegistryError(RuntimeError):
    """The method registry contradicts itself (a programming error, raised at import)."""


def check_builtin_table(table: dict[BuiltinMethod, Family], names: tuple[str, ...]) -> None:
    """``table`` has one entry per built-in name, in the order of ``names`` (``BuiltinMethod``'s).

    A real raise, not an ``assert``: ``python -O`` strips asserts, and this check is what keeps
    the Literal and the table from drifting apart at run time."""
    if tuple(table) != names:
        raise RegistryError(
            f"BUILTIN_FAMILIES lists {tuple(table)} but BuiltinMethod is {names}: "
            "one entry per built-in name, in the same order"
        )
    for name, family in table.items():
        if not isinstance(family, Family):
            raise RegistryError(f"built-in method {name!r} has {family!r}, not a Family")


check_builtin_table(BUILTIN_FAMILIES, get_args(BuiltinMethod))
_FAMILY_BY_NAME: dict[str, Family] = {str(m): f for m, f in BUILTIN_FAMILIES.items()}
BUILTIN_METHODS: tuple[BuiltinMethod, ...] = get_args(BuiltinMethod)


class UnknownMethod(ValueError):
    """A method name that is neither built in nor registered under ``cpt_vtf.methods``."""


def plugin_names() -> tuple[str, ...]:
    """Names registered under the entry point group, sorted (built-in names excluded)."""
    names = {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    return tuple(sorted(names - set(BUILTIN_METHODS)))


def known_methods() -> tuple[str, ...]:
    """Every method a run may name here: the built-in ones, then the plug-ins."""
    return (*BUILTIN_METHODS, *plugin_names())


@functools.cache
def load_plugin(name: str) -> object:
    """The object a plug-in method's entry point names (it carries ``family: Family``)."""
    if not re.fullmatch(METHOD_NAME_PATTERN, name):
        raise UnknownMethod(f"method name {name!r} does not match {METHOD_NAME_PATTERN}")
    if name in BUILTIN_FAMILIES:
        raise UnknownMethod(f"{name!r} is a built-in method, not a plug-in")
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        raise UnknownMethod(
            f"unknown method {name!r}; known: {', '.join(known_methods())} "
            f"(plug-ins register under the entry point group {ENTRY_POINT_GROUP!r})"
        )
    if len({ep.value for ep in found}) > 1:
        raise UnknownMethod(f"method {name!r} is registered twice: {[ep.value for ep in found]}")
    obj = found[0].load()
    if not isinstance(getattr(obj, "family", None), Family):
        raise UnknownMethod(f"plug-in method {name!r} ({found[0].value}) has no family: Family")
    return obj


def family_of(name: str) -> Family:
    """The family of a built-in or plug-in method; ``UnknownMethod`` if there is no such method."""
    builtin = _FAMILY_BY_NAME.get(name)
    if builtin is not None:
        return builtin
    family = getattr(load_plugin(name), "family")  # noqa: B009 (checked by load_plugin)
    if not isinstance(family, Family):  # load_plugin checked it; a real raise survives -O
        raise UnknownMethod(f"plug-in method {name!r} has no family: Family")
    return family


def learns(name: str) -> bool:
    return family_of(name).learns


def shares_db(name: str) -> bool:
    return family_of(name).shares_db
