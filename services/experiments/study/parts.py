"""The study (issue 7) as data: a plan of named parts, each a campaign or a sweep, run through the
campaign machinery with ``--resume``, and what the study adds to each part's summary.json.

``cpt study --out docs/results`` runs every part of ``PLAN`` in order (the most important first,
so a cut-short study still has its main campaign), writes ``<out>/<part>/summary.json`` (and the
campaign outputs beside it), ``<out>/<part>/study.json`` (mechanism figures: nearby-VT counts,
branches, sr by bias, sr by branch, and for sweeps each value against the reference value on
common seeds), the study's figures, and renders ``<out>/tables.md`` and the generated blocks of the
report (``study_tables``) from those files alone. Every part uses seed base 1000, so run i of any
part shares its world with run i of the main campaign.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from protocol.messages import Field_, Method, ParamValue
from protocol.methods import learns
from services.experiments.execution import Execution, Transport
from services.experiments.overrides import from_sets
from services.robot_agent.angles import wrap
from services.tracker.metrics import paired_difference
from services.tracker.records import RunResult

SEED = 1000
ALL_METHODS: tuple[Method, ...] = ("bus", "rbus", "vtf", "cvtf", "stay", "vtf+", "cvtf+")
CONTROLS_AND_LEARNERS: tuple[Method, ...] = ("bus", "stay", "vtf", "cvtf", "cvtf+")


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

    @property
    def kind(self) -> str:
        return "campaign" if self.param is None else "sweep"

    def command(self, runs: int, workers: int = 2) -> str:
        """The exact command that computes this part alone (stated under each table)."""
        sets = "".join(f" --set {k}={v}" for k, v in self.sets)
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
        "the greedy gate (SPEC 3.5): M, 4, 1",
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
        "the detection margin m (SPEC 3.1): literal Eq. 8 vs ours",
        ("S",),
        LEARNERS,
        "detection_margin",
        (0.0, 1.0, 2.0, 4.0),
        4.0,
        runs="deciding",
    ),
    Part(
        "apex",
        "the sector apex of Eq. 6 association (SPEC 3.5)",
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


def part_execution(part: Part, runs: int, *, transport: Transport = "inproc", workers: int = 2,
                   progress: bool = True, root: str = "cpt",
                   connect: str | None = None) -> Execution:  # fmt: skip
    """How one part runs: its seed base and settings, always resuming from its store."""
    return Execution(
        runs=runs, seed=part.seed, overrides=from_sets([f"{k}={v}" for k, v in part.sets]),
        transport=transport, workers=workers, resume=True, progress=progress, root=root,
        connect=connect,
    )  # fmt: skip


# -- what the study adds per part (study.json) ---------------------------------------------


def _share(num: int, den: int) -> float | None:
    return num / den if den else None


def _bias_bin(bias_rad: float) -> str:
    """Eq. 5's |beta| values at M = 8 are 12.9, 38.6, 64.3 and 90 deg: one bin each."""
    deg = abs(math.degrees(bias_rad))
    for edge, name in ((25.7, "13"), (51.4, "39"), (77.1, "64")):
        if deg < edge:
            return name
    return "90"


def cell_mechanism(results: Sequence[RunResult]) -> dict[str, Any]:
    """Why a cell's sr is what it is: nearby VTs, branches, sr by |bias| and by branch, lengths."""
    recs = [r for res in results for r in res.trackouts]
    done = [r for r in recs if r.outcome != "cut"]
    nearby = [r.n_nearby for r in recs]
    by_bias: dict[str, list[int]] = {}
    by_branch: dict[str, list[int]] = {}
    for r in done:
        won = int(r.outcome == "success")
        by_bias.setdefault(_bias_bin(r.bias_rad), []).append(won)
        by_branch.setdefault(r.branch, []).append(won)
    wins = [r for r in done if r.outcome == "success"]
    travelled = [math.hypot(r.end.x - r.start.x, r.end.y - r.start.y) for r in done]
    duration = [max(0, r.k_end - r.k_start) for r in done]
    vtf = bool(recs) and learns(recs[0].method)
    gain = [r.source_dist_start_m - r.source_dist_end_m for r in done]
    # direction travelled against upwind at the last detection point (psi_L + pi, SPEC 3.2):
    # VTF steers from it, BUS from the wind where the robot is now (Eq. 1)
    off = [
        abs(math.degrees(wrap(math.atan2(r.end.y - r.start.y, r.end.x - r.start.x)
                               - r.psi_l_rad - math.pi)))
        for r, d in zip(done, travelled, strict=True)
        if d >= 0.1
    ]  # fmt: skip
    return {
        "trackouts": len(done),
        "nearby_mean": statistics.fmean(nearby) if nearby else None,
        "nearby_max": max(nearby) if nearby else None,
        "nearby_ge1_share": _share(sum(1 for n in nearby if n >= 1), len(nearby)),
        "nearby_ge4_share": _share(sum(1 for n in nearby if n >= 4), len(nearby)),
        "nearby_ge8_share": _share(sum(1 for n in nearby if n >= 8), len(nearby)),
        "branches": dict(Counter(r.branch for r in recs)),
        "sr_by_branch": {
            k: {"n": len(v), "sr": _share(sum(v), len(v))} for k, v in sorted(by_branch.items())
        },
        "sr_by_abs_bias_deg": (
            {k: {"n": len(v), "sr": _share(sum(v), len(v))} for k, v in sorted(by_bias.items())}
            if vtf
            else None
        ),
        "stored": sum(1 for r in recs if r.stored),
        "stored_per_run": (sum(1 for r in recs if r.stored) / len(results)) if results else None,
        "travelled_mean_m": statistics.fmean(travelled) if travelled else None,
        "start_dist_mean_m": (
            statistics.fmean(r.source_dist_start_m for r in done) if done else None
        ),
        "source_gain_mean_m": statistics.fmean(gain) if gain else None,
        "away_share": _share(sum(1 for g in gain if g < -0.02), len(gain)),
        "off_upwind_l_median_deg": statistics.median(off) if off else None,
        "duration_mean_cycles": statistics.fmean(duration) if duration else None,
        "success_t_l_mean": statistics.fmean(r.t_l for r in wins) if wins else None,
        "sign_flips_mean": statistics.fmean(r.sign_flips for r in done) if done else None,
        "run_time_mean_s": statistics.fmean(res.ended.t_s for res in results) if results else None,
    }


def _value_key(value: object) -> str:
    return json.dumps(value)


def part_study(part: Part, results: Sequence[RunResult], seed: int,
               main: Sequence[RunResult] = ()) -> dict[str, Any]:  # fmt: skip
    """study.json: mechanism per cell and, in a sweep, each value against the reference value
    and (``controls_from_main``) each cell against the main campaign's controls on its seeds."""
    cells: dict[tuple[str, str, str], list[RunResult]] = {}
    for res in results:
        value = _request_value(part, res)
        cells.setdefault((res.request.field, res.request.method, _value_key(value)), []).append(res)
    mech = []
    for (field, method, value), rs in cells.items():
        entry: dict[str, Any] = {"field": field, "method": method}
        if part.param is not None:
            entry |= {"param": part.param, "value": json.loads(value)}
        mech.append(entry | cell_mechanism(rs))
    vs_ref = []
    if part.param is not None and part.reference is not None:
        ref = _value_key(part.reference)
        for (field, method, value), rs in cells.items():
            base = cells.get((field, method, ref))
            if value == ref or base is None:
                continue
            d = paired_difference(
                field, method, [r.metrics() for r in rs], method, [r.metrics() for r in base],
                seed=seed,
            )  # fmt: skip
            vs_ref.append({"param": part.param, "value": json.loads(value),
                           "reference": part.reference} | d)  # fmt: skip
    vs_controls = []
    seeds = {r.request.seed for r in results}
    for ctrl in part.controls_from_main:
        for field in part.fields:
            ctrl_runs = [r.metrics() for r in main if r.request.method == ctrl
                         and r.request.field == field and r.request.seed in seeds]  # fmt: skip
            if not ctrl_runs:
                continue
            for (f, method, value), rs in cells.items():
                if f != field:
                    continue
                d = paired_difference(
                    f, method, [r.metrics() for r in rs], ctrl, ctrl_runs, seed=seed
                )
                vs_controls.append({"param": part.param, "value": json.loads(value)} | d)
    return {"part": part.name, "mechanism": mech, "vs_reference": vs_ref,
            "vs_controls": vs_controls}  # fmt: skip


def main_results(out: Path, fields: Sequence[str], methods: Sequence[str]) -> list[RunResult]:
    """The main campaign's runs of some fields and methods, from its store (``out/main``)."""
    from services.tracker.storage import RunStore

    path = out / "main" / "runs.sqlite"
    if not path.exists():
        return []
    store = RunStore(path)
    try:
        return [r for r in store.results() if r.request.field in fields
                and r.request.method in methods]  # fmt: skip
    finally:
        store.close()


def _request_value(part: Part, res: RunResult) -> ParamValue | None:
    if part.param is None:
        return None
    req = res.request
    name = part.param.split(".")[-1]
    for side in (req.params, req.world):
        if name in side:
            return side[name]
    got = getattr(req, name, None)
    return got if isinstance(got, bool | int | float | str) else None


def write_study_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
