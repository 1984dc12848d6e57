"""The study (docs/results.md) as data: a plan of named parts, each a campaign or a sweep, run through the
campaign machinery with ``--resume``, and what the study adds to each part's summary.json.

``cpt study --out docs/results`` runs every part of ``PLAN`` in order (the most important first,
so a cut-short study still has its main campaign), writes ``<out>/<part>/summary.json`` (and the
campaign outputs beside it), ``<out>/<part>/study.json`` (mechanism figures: nearby-VT counts,
branches, sr by bias, sr by branch, and for sweeps each value against the reference value on
common seeds), the study's figures, and renders ``<out>/tables.md`` and the generated blocks of the
report (``tables``) from those files alone. Every part uses seed base 1000, so run i of any
part shares its world with run i of the main campaign.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, cast

from protocol.messages import Field_, Method, ParamValue
from services.experiments.execution import Execution, Transport
from services.experiments.overrides import PRESETS, from_sets
from services.runtime import SessionSettings

SEED = 1000
ALL_METHODS: tuple[Method, ...] = ("bus", "rbus", "vtf", "cvtf", "stay", "vtf+", "cvtf+")


@dataclass(frozen=True)
class Part:
    """One named part: a campaign (``param`` None) or a sweep of ``param`` over ``values``."""

    name: str
    question: str  # what it answers, one line (tables.md shows it)
    fields: tuple[Field_, ...]
    methods: tuple[Method, ...]
    param: str | None = None
    values: tuple[ParamValue, ...] = ()
    reference: ParamValue | None = None  # the default value: the others are paired against it
    # which of --runs / --sweep-runs / --deciding-runs it takes
    runs: Literal["main", "sweep", "deciding"] = "sweep"
    sets: tuple[tuple[str, ParamValue], ...] = ()
    seed: int = SEED
    figure: str = ""  # the paper's figure it reproduces, if any
    # Controls that do not read ``param`` (VTF-only settings): taken from the main campaign's runs
    # on the same seeds instead of being run again for every value.
    controls_from_main: tuple[Method, ...] = ()
    sequence: int = 0  # K > 1: fleet-memory sequences of K runs (design §6.2)

    @property
    def kind(self) -> str:
        return "campaign" if self.param is None else "sweep"

    def command(self, runs: int, workers: int = 2) -> str:
        """The exact command that computes this part alone (stated under each table)."""
        sets = "".join(f" --set {k}={v}" for k, v in self.sets)
        if self.sequence > 1:
            sets += f" --sequence {self.sequence}"
        common = (
            f"--runs {runs} --seed {self.seed} --transport inproc --workers {workers}{sets} "
            f"--out docs/results/{self.name} --resume"
        )
        if self.param is None:
            return (
                f"cpt campaign --fields {','.join(self.fields)} "
                f"--methods {','.join(self.methods)} {common}"
            )
        return (
            f"cpt sweep --param {self.param} --values {','.join(str(v) for v in self.values)} "
            f"--field {','.join(self.fields)} --method {','.join(self.methods)} {common}"
        )


VTF_ONLY_CONTROLS: tuple[Method, ...] = ("bus", "stay")
FLEET_METHODS = (
    "bus",
    "rbus",
    "stay",
    "vtf",
    "cvtf",
    "cvtf+",
    "vtf-ctx",
    "cvtf-ctx",
    "cvtf-ctx-frozen",
)
LEARNERS: tuple[Method, ...] = ("bus", "stay", "cvtf", "cvtf+")

PLAN: tuple[Part, ...] = (
    Part(
        "main",
        "the paper's campaign (Figs. 12-15, Table 1) with the controls and variants beside",
        ("M", "S", "N"),
        ALL_METHODS,
        runs="main",
    ),
    # -- the paper's sweeps (Figs. 9-11), field S --
    Part(
        "lambda",
        "Fig. 9: the Track-Out cycle limit",
        ("S",),
        ("bus", "cvtf", "stay"),
        "lambda",
        (10, 18, 26),
        18,
        figure="Fig. 9",
    ),
    Part(
        "delta",
        "Fig. 10: the adaptive-threshold constant",
        ("S",),
        ("bus", "cvtf", "stay"),
        "delta",
        (0.1, 0.5, 0.9),
        0.5,
        figure="Fig. 10",
    ),
    Part(
        "epsilon",
        "Fig. 11: exploration rate",
        ("S",),
        ("cvtf", "cvtf+"),
        "epsilon",
        (0.01, 0.1, 0.3),
        0.01,
        figure="Fig. 11",
        controls_from_main=VTF_ONLY_CONTROLS,
    ),
    Part(
        "gamma",
        "Fig. 11: discount",
        ("S",),
        ("cvtf", "cvtf+"),
        "gamma",
        (0.1, 0.5, 0.9),
        0.9,
        figure="Fig. 11",
        controls_from_main=VTF_ONLY_CONTROLS,
    ),
    Part(
        "alpha",
        "Fig. 11: learning rate",
        ("S",),
        ("cvtf", "cvtf+"),
        "alpha",
        (0.1, 0.5, 0.9),
        0.5,
        figure="Fig. 11",
        controls_from_main=VTF_ONLY_CONTROLS,
    ),
    # -- what decides the outcome, each against the controls --
    Part(
        "fan_period",
        "does the plume come back by itself within a Track-Out?",
        ("M", "S"),
        LEARNERS,
        "fan_period_s",
        (6.0, 12.0, 24.0, 48.0),
        24.0,
        runs="deciding",
    ),
    Part(
        "turn_rate",
        "what turning costs a large bias",
        ("S",),
        LEARNERS,
        "turn_rate_deg_s",
        (15.0, 30.0, 90.0, "instant"),
        30.0,
        runs="deciding",
    ),
    Part(
        "min_nearby",
        "the greedy gate (design §3.5): M, 4, 1",
        ("S",),
        ("vtf", "cvtf"),
        "min_nearby",
        (8, 4, 1),
        8,
        controls_from_main=VTF_ONLY_CONTROLS,
        runs="deciding",
    ),
    Part(
        "margin",
        "the detection margin m (design §3.1): literal Eq. 8 vs ours",
        ("S",),
        LEARNERS,
        "detection_margin",
        (0.0, 1.0, 2.0, 4.0),
        4.0,
        runs="deciding",
    ),
    Part(
        "apex",
        "the sector apex of Eq. 6 association (design §3.5)",
        ("S",),
        ("vtf+", "cvtf+"),
        "sector_apex",
        ("start", "query"),
        "start",
        controls_from_main=VTF_ONLY_CONTROLS,
        runs="deciding",
    ),
    Part(
        "store_failures",
        "storing failed Track-Outs as VTs (r = 0)",
        ("S",),
        ("cvtf", "vtf+", "cvtf+"),
        "store_failures",
        (False, True),
        False,
        controls_from_main=VTF_ONLY_CONTROLS,
        runs="deciding",
    ),
    Part(
        "fifo_n",
        "the FIFO size N",
        ("S",),
        ("cvtf", "cvtf+"),
        "N",
        (50, 200, 1000),
        200,
        controls_from_main=VTF_ONLY_CONTROLS,
        runs="deciding",
    ),
    Part(
        "paper_literal",
        "the main campaign with the paper-literal preset (design §6.1): failures stored with "
        "r = 0, a re-contact at T_L = lambda a failure",
        ("M", "S", "N"),
        ("bus", "rbus", "vtf", "cvtf", "stay", "cvtf+"),
        sets=PRESETS["paper-literal"],
        runs="deciding",
    ),
    Part(
        "vt_radius",
        "the VT neighbourhood radius apart from d_th (design §6.2), failures stored",
        ("S",),
        ("cvtf", "cvtf+"),
        "vt_radius_m",
        (0.45, 0.9, 1.35),
        0.45,
        sets=(("store_failures", True),),
        runs="deciding",
    ),
    Part(
        "fleet_dev",
        "fleet memory on development seeds (design §6.2): the learners and their frozen form "
        "in sequences of 10 runs",
        ("M", "S", "N"),
        # plug-in methods (design §6.3) are not in the built-in Method literal
        cast("tuple[Method, ...]", FLEET_METHODS),
        sequence=10,
        runs="deciding",
    ),
    Part(
        "main_m2",
        "the main campaign at detection margin m = 2, where sr is at the paper's level",
        ("M", "S", "N"),
        ("bus", "rbus", "vtf", "cvtf", "stay", "cvtf+"),
        sets=(("detection_margin", 2.0),),
        runs="deciding",
    ),
    Part(
        "n_robots",
        "robots sharing one cVTF database",
        ("S",),
        LEARNERS,
        "n_robots",
        (4, 8, 16),
        4,
        runs="deciding",
    ),
    # -- the study in computed air (docs/world_sim.md "Computed airflow") --
    Part(
        "main_cfd",
        "the main campaign in CFD air (airflow = cfd): every method and control, the same seeds",
        ("M", "S", "N"),
        ALL_METHODS,
        sets=(("airflow", "cfd"),),
        runs="main",
    ),
)


class StudyError(ValueError):
    """A bad ``--only`` list or plan."""


def select(names: str | None, plan: Sequence[Part] = PLAN) -> list[Part]:
    """The parts named in ``--only`` (comma list), in plan order; all of them without it."""
    if not names:
        return list(plan)
    want = [n.strip() for n in names.split(",") if n.strip()]
    known = {p.name for p in plan}
    bad = [n for n in want if n not in known]
    if bad:
        raise StudyError(f"--only: unknown part(s) {bad}; parts: {', '.join(p.name for p in plan)}")
    return [p for p in plan if p.name in want]


def part_runs(part: Part, runs: int, sweep_runs: int, deciding_runs: int | None = None) -> int:
    if part.runs == "main":
        return runs
    if part.runs == "deciding" and deciding_runs is not None:
        return deciding_runs
    return sweep_runs


def part_execution(
    part: Part,
    runs: int,
    *,
    transport: Transport = "inproc",
    workers: int = 2,
    progress: bool = True,
    root: str = "cpt",
    connect: str | None = None,
    security: SessionSettings | None = None,
    cluster: str | None = None,
) -> Execution:
    """How one part runs: its seed base and settings, always resuming from its store
    (``security``: the session of a secured deployment, as ``--security DIR`` gives it;
    ``cluster``: ``local`` or a Dask scheduler's address, as ``--cluster`` gives it)."""
    return Execution(
        runs=runs,
        seed=part.seed,
        overrides=from_sets([f"{k}={v}" for k, v in part.sets]),
        transport=transport,
        workers=workers,
        resume=True,
        progress=progress,
        root=root,
        connect=connect,
        sequence=part.sequence,
        security=security,
        cluster=cluster,
    )
