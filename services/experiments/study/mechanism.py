"""What the study adds to each part's summary.json: study.json, the mechanism behind the numbers.

Per cell: stored and nearby VTs, branches and their sr, sr by |bias|, source gain, the angle to
upwind at the last detection point; in a sweep, each value against the reference value on common
seeds, and each cell against the main campaign's controls (``Part.controls_from_main``).
"""

from __future__ import annotations

import json
import math
import statistics
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from protocol.messages import ParamValue
from protocol.methods import learns
from services.experiments.paired import paired_difference
from services.experiments.study.parts import Part
from services.robot_agent.angles import wrap
from services.tracker.metrics import source_distances, source_gain_m
from services.tracker.records import RunResult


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
    gain = [source_gain_m(r) for r in done]
    # direction travelled against upwind at the last detection point (psi_L + pi, design §3.2):
    # VTF steers from it, BUS from the wind where the robot is now (Eq. 1)
    off = [
        abs(
            math.degrees(
                wrap(math.atan2(r.end.y - r.start.y, r.end.x - r.start.x) - r.psi_l_rad - math.pi)
            )
        )
        for r, d in zip(done, travelled, strict=True)
        if d >= 0.1
    ]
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
            statistics.fmean(source_distances(r)[0] for r in done) if done else None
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


def part_study(
    part: Part, results: Sequence[RunResult], seed: int, main: Sequence[RunResult] = ()
) -> dict[str, Any]:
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
                field,
                method,
                [r.metrics() for r in rs],
                method,
                [r.metrics() for r in base],
                seed=seed,
            )
            vs_ref.append(
                {"param": part.param, "value": json.loads(value), "reference": part.reference} | d
            )
    vs_controls = []
    seeds = {r.request.seed for r in results}
    for ctrl in part.controls_from_main:
        for field in part.fields:
            ctrl_runs = [
                r.metrics()
                for r in main
                if r.request.method == ctrl and r.request.field == field and r.request.seed in seeds
            ]
            if not ctrl_runs:
                continue
            for (f, method, value), rs in cells.items():
                if f != field:
                    continue
                d = paired_difference(
                    f, method, [r.metrics() for r in rs], ctrl, ctrl_runs, seed=seed
                )
                vs_controls.append({"param": part.param, "value": json.loads(value)} | d)
    return {
        "part": part.name,
        "mechanism": mech,
        "vs_reference": vs_ref,
        "vs_controls": vs_controls,
    }


def main_results(out: Path, fields: Sequence[str], methods: Sequence[str]) -> list[RunResult]:
    """The main campaign's runs of some fields and methods, from its store (``out/main``)."""
    from services.tracker.storage import RunStore

    path = out / "main" / "runs.sqlite"
    if not path.exists():
        return []
    store = RunStore(path)
    try:
        return [
            r for r in store.results() if r.request.field in fields and r.request.method in methods
        ]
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
