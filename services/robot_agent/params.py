"""Every parameter of the robot agent (design §3.6 and 3.7), with its default and its wire name.

A run's ``RunRequest.params`` is a flat map of scalars; ``AgentParams.from_params(params, method)``
turns it into this frozen record and refuses unknown names and bad values with a message that says
what is allowed. Angles travel in degrees on the wire (``*_deg``) and are kept in radians here.
The method names the Track-Out strategy (``services.robot_agent.methods``, plug-ins included) and
may set defaults of its own (``param_defaults``; vtf+ / cvtf+: ``min_nearby = 1`` counted over
associated VTs, design §3.7), which the request overrides.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal, get_args

from protocol.methods import UnknownMethod, family_of

SectorApex = Literal["start", "query"]
GateOn = Literal["nearby", "associated"]


class ParamError(ValueError):
    """A run parameter the agent cannot use: unknown name or a value out of range."""


@dataclass(frozen=True, slots=True)
class AgentParams:
    method: str = "vtf"  # a registered Track-Out method (protocol.methods)
    # -- Track-Out and learning (design §3.6) --
    lambda_cycles: int = 18  # Track-Out cycle limit (lambda)
    delta: float = 0.5  # Eq. 8 adaptive-threshold constant
    epsilon: float = 0.01  # epsilon-greedy exploration probability
    gamma: float = 0.9  # discount rate (Eq. 3, Eq. 7)
    alpha: float = 0.5  # learning rate (Eq. 3, Eq. 7)
    n_actions: int = 8  # M, even (Eq. 5)
    beta_bar_rad: float = math.pi / 2  # bias bound beta_bar (design §3.4: 90 deg)
    fifo_n: int = 200  # N, FIFO size of the VT database
    min_nearby: int = 8  # VTs within d_th of s needed for the epsilon-greedy branch (default M)
    # What min_nearby counts (Fig. 5 line 2): VTs within d_th of s (vtf, cvtf: design §3.5), or VTs
    # associated with some action (vtf+, cvtf+: "as soon as one VT is associated", design §3.7).
    gate_on: GateOn = "nearby"
    sector_apex: SectorApex = "start"  # apex of the association sector: the VT's start or s
    store_failures: bool = False  # also push failed Track-Outs (r = 0) into the database
    # Fig. 5 read literally (design §6.1): a re-contact at T_L = lambda is a failure.
    success_before_lambda: bool = False
    # Radius of a VT neighbourhood (Eq. 6 "nearby", the gate), apart from d_th's other uses
    # (APF repulsion range, source radius): design §6.2.
    vt_radius_m: float = 0.45
    bus_bias_rad: float = math.radians(10.0)  # |beta| of BUS / rBUS (Eq. 1, Eq. 9)
    # -- detection (design §3.1) --
    # Margin m of Eq. 8 in sensor counts. The world's gas reading is in 10-bit ADC counts with
    # clean-air white noise sigma 1.0 count; 4 sigma keeps false detections under 1 %.
    detection_margin: float = 4.0
    # -- motion (design §3.3) --
    v_max_m_s: float = 0.15
    turn_rate_rad_s: float = math.radians(30.0)
    d_th_m: float = 0.45  # neighbourhood, repulsion range, source radius
    d_big_m: float = 4.0  # Eq. 10 goal distance
    d_ss_m: float = 0.8  # Eq. 11 casting span
    robot_radius_m: float = 0.15  # body radius used by the potential field [ours]
    goal_tol_m: float = 0.1  # a casting / parking goal counts as reached within this [ours]
    wind_samples: int = 4  # moving average of the absolute wind: 2 s at 0.5 s cycles (design §3.2)
    # -- the policy method (services/research): a callable obs -> action by import path --
    policy: str = ""  # "package.module:attribute"
    policy_arg: str = ""  # if set, the attribute is a factory called with it (e.g. a file path)
    # -- run (taken from RunStarted by the Agent) --
    cycle_s: float = 0.5
    time_limit_s: float = 600.0

    @property
    def shared_db(self) -> bool:
        """The method's family: it uses the run's shared VT database (protocol.methods)."""
        return family_of(self.method).shares_db

    @property
    def learns(self) -> bool:
        """The method's family: it reads and writes a VT database."""
        return family_of(self.method).learns

    @property
    def sector_radius_m(self) -> float:
        """Farthest a robot gets in one Track-Out: lambda * v_max * cycle (design §3.5)."""
        return self.lambda_cycles * self.v_max_m_s * self.cycle_s

    @classmethod
    def from_params(
        cls, params: Mapping[str, bool | int | float | str], method: str
    ) -> AgentParams:
        """Build from a request's ``params`` map; raise ``ParamError`` on anything unusable."""
        # The registry imports the methods (a plug-in may import this module): look it up late.
        from services.robot_agent.methods.registry import method_class

        try:
            defaults = method_class(method).param_defaults
        except UnknownMethod as exc:
            raise ParamError(str(exc)) from None
        values: dict[str, object] = {"method": method}
        for name, raw in {**defaults, **params}.items():
            spec = _WIRE.get(name)
            if spec is None:
                raise ParamError(
                    f"unknown robot-agent parameter {name!r}; known: {', '.join(sorted(_WIRE))}"
                )
            field_name, convert = spec
            try:
                values[field_name] = convert(raw)
            except (TypeError, ValueError) as exc:
                raise ParamError(f"parameter {name}={raw!r}: {exc}") from None
        if "min_nearby" not in values:
            values["min_nearby"] = values.get("n_actions", _DEFAULT_M)  # default M (design §3.5)
        out = cls(**values)  # type: ignore[arg-type]
        out.check()
        return out

    def with_run(self, cycle_s: float, time_limit_s: float) -> AgentParams:
        return dataclasses.replace(self, cycle_s=cycle_s, time_limit_s=time_limit_s)

    def check(self) -> None:
        """Raise ParamError if any value is out of its range."""
        problems: list[str] = []

        def need(ok: bool, text: str) -> None:
            if not ok:
                problems.append(text)

        need(self.lambda_cycles >= 4, "lambda must be >= 4 (a Track-Out starts at T_L = 3)")
        need(0.0 <= self.delta < 1.0, "delta must be in [0, 1)")
        need(0.0 <= self.epsilon <= 1.0, "epsilon must be in [0, 1]")
        need(0.0 <= self.gamma <= 1.0, "gamma must be in [0, 1]")
        need(0.0 <= self.alpha <= 1.0, "alpha must be in [0, 1]")
        need(self.n_actions >= 2 and self.n_actions % 2 == 0, "M must be an even integer >= 2")
        need(0.0 < self.beta_bar_rad <= math.pi / 2, "beta_bar_deg must be in (0, 90]")
        need(self.fifo_n >= 1, "N must be >= 1")
        need(self.min_nearby >= 1, "min_nearby must be >= 1")
        need(self.sector_apex in get_args(SectorApex), "sector_apex must be 'start' or 'query'")
        need(self.gate_on in get_args(GateOn), "gate_on must be 'nearby' or 'associated'")
        need(0.0 <= self.bus_bias_rad <= math.pi / 2, "bus_bias_deg must be in [0, 90]")
        need(self.detection_margin >= 0.0, "detection_margin must be >= 0")
        need(0.0 < self.v_max_m_s <= 1.0, "v_max_m_s must be in (0, 1]")
        need(
            0.0 < self.turn_rate_rad_s <= math.radians(720) or math.isinf(self.turn_rate_rad_s),
            "turn_rate_deg_s must be in (0, 720], or 'instant'",
        )
        for name in ("d_th_m", "vt_radius_m", "d_big_m", "d_ss_m", "robot_radius_m", "goal_tol_m"):
            need(getattr(self, name) > 0.0, f"{name} must be > 0")
        need(1 <= self.wind_samples <= 100, "wind_samples must be in [1, 100]")
        need(self.cycle_s > 0.0, "cycle_s must be > 0")
        if problems:
            raise ParamError("; ".join(problems))


_DEFAULT_M = 8


def _number(raw: object) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise TypeError("expected a number")
    value = float(raw)
    if not math.isfinite(value):
        raise ValueError("must be finite")
    return value


def _integer(raw: object) -> int:
    if isinstance(raw, bool):
        raise TypeError("expected an integer")
    if isinstance(raw, float) and raw.is_integer():
        return int(raw)
    if not isinstance(raw, int):
        raise TypeError("expected an integer")
    return raw


def _degrees(raw: object) -> float:
    return math.radians(_number(raw))


def _turn_rate(raw: object) -> float:
    """deg/s -> rad/s; 0, inf or "instant" mean instant turning (as the world reads it)."""
    if isinstance(raw, str) and raw.strip().lower() in ("instant", "inf"):
        return math.inf
    if isinstance(raw, int | float) and not isinstance(raw, bool) and (raw == 0 or math.isinf(raw)):
        return math.inf
    return _degrees(raw)


def _flag(raw: object) -> bool:
    if not isinstance(raw, bool):
        raise TypeError("expected true or false")
    return raw


def _text(raw: object) -> str:
    if not isinstance(raw, str):
        raise TypeError("expected a string")
    return raw


# wire name -> (field, converter). Names follow design §3.6; physical ones carry their unit.
_WIRE: dict[str, tuple[str, Callable[[object], object]]] = {
    "lambda": ("lambda_cycles", _integer),
    "delta": ("delta", _number),
    "epsilon": ("epsilon", _number),
    "gamma": ("gamma", _number),
    "alpha": ("alpha", _number),
    "M": ("n_actions", _integer),
    "beta_bar_deg": ("beta_bar_rad", _degrees),
    "N": ("fifo_n", _integer),
    "min_nearby": ("min_nearby", _integer),
    "sector_apex": ("sector_apex", _text),
    "gate_on": ("gate_on", _text),
    "policy": ("policy", _text),
    "policy_arg": ("policy_arg", _text),
    "store_failures": ("store_failures", _flag),
    "success_before_lambda": ("success_before_lambda", _flag),
    "vt_radius_m": ("vt_radius_m", _number),
    "bus_bias_deg": ("bus_bias_rad", _degrees),
    "detection_margin": ("detection_margin", _number),
    "v_max_m_s": ("v_max_m_s", _number),
    "turn_rate_deg_s": ("turn_rate_rad_s", _turn_rate),
    "d_th_m": ("d_th_m", _number),
    "d_big_m": ("d_big_m", _number),
    "d_ss_m": ("d_ss_m", _number),
    "robot_radius_m": ("robot_radius_m", _number),
    "goal_tol_m": ("goal_tol_m", _number),
    "wind_samples": ("wind_samples", _integer),
}
WIRE_NAMES: frozenset[str] = frozenset(_WIRE)
