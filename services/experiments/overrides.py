"""Run parameters set by a command (``--set name=value``, ``--config FILE.toml``), routed by name.

A ``RunRequest`` carries three kinds of settings: fields of the request itself (``n_robots``,
``time_limit_s``, ``clock``), robot-agent parameters (``params``, design §3.6, names from
``services.robot_agent.params``) and world parameters (``world``, design §4, names from
``services.world_sim.params``). A bare name goes where it is known; a name both sides know (the
robot's physical limits: ``v_max_m_s``, ``turn_rate_deg_s``, ``robot_radius_m``) goes to both, so
the agent plans with the limits the world enforces. ``agent.NAME`` / ``world.NAME`` force one side.
An unknown name is refused with the list of known ones, never silently dropped.

A TOML file holds the same names: top-level keys are routed as above; tables ``[agent]``,
``[world]`` and ``[run]`` force the side.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.messages import ParamValue

REQUEST_FIELDS = frozenset({"n_robots", "time_limit_s", "clock", "pace"})


class OverrideError(ValueError):
    """A parameter name or value a command cannot use; the message says what is allowed."""


def agent_names() -> frozenset[str]:
    from services.robot_agent.params import WIRE_NAMES

    return WIRE_NAMES


def world_names() -> frozenset[str]:
    from services.world_sim.params import WorldParams

    return frozenset(WorldParams.names())


@dataclass(frozen=True)
class Overrides:
    """Settings applied to every run of a command, by destination."""

    request: dict[str, ParamValue] = field(default_factory=dict)
    params: dict[str, ParamValue] = field(default_factory=dict)
    world: dict[str, ParamValue] = field(default_factory=dict)

    def merged(self, other: Overrides) -> Overrides:
        """``other`` wins where both set a name."""
        return Overrides(
            request=self.request | other.request,
            params=self.params | other.params,
            world=self.world | other.world,
        )

    def to_json(self) -> dict[str, dict[str, ParamValue]]:
        return {
            "request": dict(self.request),
            "params": dict(self.params),
            "world": dict(self.world),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Mapping[str, ParamValue]]) -> Overrides:
        return cls(
            request=dict(data.get("request", {})),
            params=dict(data.get("params", {})),
            world=dict(data.get("world", {})),
        )


def parse_value(text: str) -> ParamValue:
    """``--set`` values: true/false, integers, floats, else the string itself ("instant")."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text.strip()


def route(name: str, value: ParamValue) -> Overrides:
    """Where one setting goes (see the module docstring)."""
    side, _, bare = name.partition(".")
    if bare:
        if side == "agent" or side == "params":
            _known(bare, agent_names(), "robot-agent")
            return Overrides(params={bare: value})
        if side == "world":
            _known(bare, world_names(), "world")
            return Overrides(world={bare: value})
        if side in ("run", "request"):
            _known(bare, REQUEST_FIELDS, "run request")
            return Overrides(request={bare: value})
        raise OverrideError(f"{name!r}: prefix must be agent., world. or run.")
    if name in REQUEST_FIELDS:
        return Overrides(request={name: value})
    in_agent, in_world = name in agent_names(), name in world_names()
    if not (in_agent or in_world):
        known = sorted(REQUEST_FIELDS | agent_names() | world_names())
        raise OverrideError(f"unknown parameter {name!r}; known: {', '.join(known)}")
    return Overrides(
        params={name: value} if in_agent else {},
        world={name: value} if in_world else {},
    )


def _known(name: str, names: Iterable[str], what: str) -> None:
    if name not in names:
        raise OverrideError(f"unknown {what} parameter {name!r}; known: {', '.join(sorted(names))}")


def from_sets(items: Iterable[str]) -> Overrides:
    """Parse ``--set name=value`` items, in order (a later one wins)."""
    out = Overrides()
    for item in items:
        name, eq, text = item.partition("=")
        if not eq or not name.strip():
            raise OverrideError(f"--set {item!r}: expected name=value")
        out = out.merged(route(name.strip(), parse_value(text)))
    return out


# Named settings (``--preset NAME``): each a set of ``--set`` items under one name.
PRESETS: dict[str, tuple[tuple[str, ParamValue], ...]] = {
    # design §6.1, Fig. 5 read literally: every Track-Out pushes a VT (failures with r = 0), and
    # a re-contact is a success only while T_L < lambda.
    "paper-literal": (("store_failures", True), ("success_before_lambda", True)),
}


def from_preset(name: str) -> Overrides:
    sets = PRESETS.get(name)
    if sets is None:
        raise OverrideError(f"--preset {name!r}: unknown; presets: {', '.join(sorted(PRESETS))}")
    out = Overrides()
    for key, value in sets:
        out = out.merged(route(key, value))
    return out


def from_toml(path: str | Path) -> Overrides:
    try:
        data: dict[str, Any] = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise OverrideError(f"--config {path}: {exc}") from None
    out = Overrides()
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in ("agent", "world", "run"):
                raise OverrideError(f"--config {path}: table [{key}] must be agent, world or run")
            for name, v in value.items():
                out = out.merged(route(f"{key}.{name}", _scalar(path, name, v)))
        else:
            out = out.merged(route(key, _scalar(path, key, value)))
    return out


def _scalar(path: str | Path, name: str, value: object) -> ParamValue:
    if isinstance(value, bool | int | float | str):
        return value
    raise OverrideError(f"--config {path}: {name} must be a number, a string or a boolean")
