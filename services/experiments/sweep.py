"""Parameter sweeps (design §5, the paper's Figs. 9 to 11) and the plan of ``cpt reproduce``.

A sweep is a campaign whose cells differ by one setting: any design §3.6 parameter, any world
parameter or a request field (``n_robots``), routed by ``overrides.route``. Run i of every value
uses the same seed, so values are compared on common worlds as methods are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from protocol.messages import Field_, Method, ParamValue
from services.experiments.campaign import Cell
from services.experiments.overrides import parse_value, route


def sweep_cells(
    param: str, values: Sequence[ParamValue], fields: Sequence[Field_], methods: Sequence[Method]
) -> list[Cell]:
    return [
        Cell(field=f, method=m, overrides=route(param, v), param=param, value=v)
        for f in fields
        for v in values
        for m in methods
    ]


def parse_values(text: str) -> list[ParamValue]:
    values = [parse_value(v) for v in text.split(",") if v.strip()]
    if not values:
        raise ValueError(f"--values {text!r}: give at least one value, comma-separated")
    return values


@dataclass(frozen=True)
class SweepSpec:
    param: str
    values: tuple[ParamValue, ...]
    methods: tuple[Method, ...]
    figure: str  # which of the paper's figures it reproduces
    fields: tuple[Field_, ...] = ("S",)


# The paper's sweeps. Figs. 9 and 10 (lambda, delta) compare BUS and cVTF by trajectories; Fig. 11
# the sr of cVTF in field S for three values each of epsilon, gamma and alpha. The tested values of
# Fig. 11 are not in the paper's text [ours]: each set brackets the chosen value (0.01, 0.9, 0.5).
REPRODUCE_SWEEPS: tuple[SweepSpec, ...] = (
    SweepSpec("lambda", (10, 18, 26), ("bus", "cvtf"), "Fig. 9"),
    SweepSpec("delta", (0.1, 0.5, 0.9), ("bus", "cvtf"), "Fig. 10"),
    SweepSpec("epsilon", (0.01, 0.1, 0.3), ("cvtf",), "Fig. 11"),
    SweepSpec("gamma", (0.5, 0.7, 0.9), ("cvtf",), "Fig. 11"),
    SweepSpec("alpha", (0.1, 0.5, 0.9), ("cvtf",), "Fig. 11"),
)
REPRODUCE_FIELDS: tuple[Field_, ...] = ("M", "S", "N")
REPRODUCE_METHODS: tuple[Method, ...] = ("bus", "rbus", "vtf", "cvtf", "stay", "vtf+", "cvtf+")

# design §5: "sweeps what decides the outcome" -- beside the paper's, each against the controls.
# (`cpt reproduce --extra-sweeps`; `cpt study` goes further.)
DECIDING_SWEEPS: tuple[SweepSpec, ...] = (
    SweepSpec(
        "fan_period_s", (6.0, 12.0, 24.0, 48.0), ("bus", "cvtf", "stay"), "design §4 fan period"
    ),
    SweepSpec(
        "turn_rate_deg_s", (15.0, 30.0, 90.0), ("bus", "cvtf", "stay"), "design §3.3 turn rate"
    ),
    SweepSpec("min_nearby", (8, 4, 1), ("cvtf", "bus"), "design §3.5 greedy gate"),
    SweepSpec("detection_margin", (0.0, 4.0), ("bus", "cvtf", "stay"), "design §3.1 margin m"),
)
ALL_SWEEPS: tuple[SweepSpec, ...] = REPRODUCE_SWEEPS + DECIDING_SWEEPS
