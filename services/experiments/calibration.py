"""Calibration (``cpt calibrate``): the world settings the paper does not give, fitted to the
numbers it prints, on development seeds (docs/results.md section 11).

The targets are the paper's text (Section 5.2): cVTF's sr in M, S and N (58.57 %, 48.91 %,
50.13 %), the mean cys over all fields of BUS, rBUS, VTF and cVTF (8.96, 8.39, 8.02, 7.36), and of
its Fig. 16a only what the text says, "the majority of measured wind magnitudes ranged from 30 cm/s
to 200 cm/s": at least half of the wind speeds where the plume is (c > 1 ppm, as the wind table
of docs/world_sim.md samples them) lie in 0.3-2.0 m/s. The free settings are the fan period, the
detection margin m, the room flow (read by the kinematic air only), the puff release rate and the
air itself (kinematic or CFD).

A trial is a small campaign, fields M, S, N x BUS, rBUS, cVTF on the same development seeds for
every trial (common random numbers: trials differ by their settings, not their worlds). VTF is not
run: with the gate of M = 8 nearby VTs never met, VTF and cVTF draw the same random biases run for
run (docs/results.md section 3), so cVTF's cys stands for both, and the paper's VTF-cVTF gap in cys
is a target no setting of ours can meet. The loss is a sum of squares in units a reader can weigh:
5 points of sr, half a cycle of cys, 10 points of the wind share below one half. Optuna's TPE
sampler (seeded: the same trials on a rerun) proposes the settings.

The fit's uncertainty: each trial's loss and target statistics are bootstrapped over its runs
(resampling run indices, the same for every cell, as the paired intervals of the study do), and the
"near-best" set is every trial whose loss lies within two bootstrap standard deviations of the
best one's; the spread of its settings is the fit's uncertainty as this budget can state it.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocol.messages import Field_, Method, ParamValue, RunRequest
from services.experiments.execution import Execution, run_campaign
from services.experiments.overrides import from_sets
from services.experiments.report import PAPER_CYS_MEAN_ALL_FIELDS, PAPER_SR

FIELDS: tuple[Field_, ...] = ("M", "S", "N")
METHODS: tuple[Method, ...] = ("bus", "rbus", "cvtf")
# cVTF's runs stand for VTF's (see the module doc): the cys target of each method, and whose runs
CYS_OF: dict[str, str] = {"bus": "bus", "rbus": "rbus", "vtf": "cvtf", "cvtf": "cvtf"}
TARGET_SR: dict[str, float] = {f: PAPER_SR[(f, "cvtf")] for f in FIELDS}
TARGET_CYS: dict[str, float] = dict(PAPER_CYS_MEAN_ALL_FIELDS)
WIND_BAND_M_S = (0.3, 2.0)  # paper, Section 5.3: "from 30 cm/s to 200 cm/s"
WIND_MAJORITY = 0.5  # "the majority"
SR_UNIT, CYS_UNIT, WIND_UNIT = 0.05, 0.5, 0.1
NEAR_BEST_SD = 2.0
BOOTSTRAP = 200
WIND_SECONDS = 30.0  # simulated seconds of the wind-share measure, per field


@dataclass(frozen=True)
class Setting:
    """One free world setting and the range it is searched over."""

    name: str
    low: float = 0.0
    high: float = 0.0
    step: float | None = None
    choices: tuple[str, ...] = ()
    why: str = ""


SPACE: tuple[Setting, ...] = (
    Setting("airflow", choices=("kinematic", "cfd"), why="the air (docs/world_sim.md)"),
    # steps of 12 s: a CFD flow is solved once per period and field (10-20 s) and cached
    # (docs/world_sim.md); 6 s is left out, section 4.1 shows every method alike there
    Setting("fan_period_s", 12.0, 48.0, 12.0, why="the fans' sweep period (section 4.1)"),
    Setting("detection_margin", 0.0, 4.0, 0.5, why="m of Eq. 8, ADC counts (section 4.4)"),
    Setting("room_flow_m_s", 0.0, 0.3, 0.05, why="room flow rms, kinematic air only"),
    Setting("release_rate_hz", 5.0, 40.0, 5.0, why="puffs per second"),
)


def sets_of(params: Mapping[str, ParamValue]) -> list[str]:
    """A trial's settings as ``--set NAME=VALUE`` strings, in the space's order."""
    return [f"{s.name}={params[s.name]}" for s in SPACE if s.name in params]


# -- the statistics a trial is judged on (pure: from a campaign summary) --------------------


def target_stats(summary: Mapping[str, Any], idx: Sequence[int] | None = None) -> dict[str, Any]:
    """cVTF's pooled sr per field and each method's mean cys over all fields (the mean of the
    per-run means of the runs with a success, as docs/results.md's cys table), over the runs
    ``idx`` (all by default; a bootstrap passes resampled indices)."""
    by = {(c["field"], c["method"]): c for c in summary["cells"]}
    sr: dict[str, float | None] = {}
    for f in FIELDS:
        c = by.get((f, "cvtf"))
        if c is None:  # a campaign without the cell: no statistic (the loss counts 3 units)
            sr[f] = None
            continue
        ii = range(len(c["successes_per_run"])) if idx is None else idx
        den = sum(c["trackouts_per_run"][i] for i in ii)
        sr[f] = sum(c["successes_per_run"][i] for i in ii) / den if den else None
    cys: dict[str, float | None] = {}
    for target, m in CYS_OF.items():
        vals = []
        for f in [f for f in FIELDS if (f, m) in by]:
            per_run = by[(f, m)]["cys_per_run"]
            ii = range(len(per_run)) if idx is None else idx
            vals += [per_run[i] for i in ii if per_run[i] is not None]
        cys[target] = float(np.mean(vals)) if vals else None
    return {"sr": sr, "cys": cys}


def loss_terms(stats: Mapping[str, Any], wind_share: float) -> dict[str, float]:
    """Each target's squared error in its unit (a missing statistic counts 3 units)."""
    terms: dict[str, float] = {}
    for f, t in TARGET_SR.items():
        v = stats["sr"][f]
        terms[f"sr {f}"] = 9.0 if v is None else ((v - t) / SR_UNIT) ** 2
    for m, t in TARGET_CYS.items():
        v = stats["cys"][m]
        terms[f"cys {m}"] = 9.0 if v is None else ((v - t) / CYS_UNIT) ** 2
    terms["wind"] = (max(0.0, WIND_MAJORITY - wind_share) / WIND_UNIT) ** 2
    return terms


def loss(stats: Mapping[str, Any], wind_share: float) -> float:
    return float(sum(loss_terms(stats, wind_share).values()))


def bootstrap(
    summary: Mapping[str, Any], wind_share: float, seed: int, n: int = BOOTSTRAP
) -> dict[str, Any]:
    """The loss and each target statistic over ``n`` resamplings of the run indices."""
    runs = len(summary["cells"][0]["successes_per_run"])
    rng = np.random.default_rng([seed, 23])
    losses: list[float] = []
    srs: dict[str, list[float]] = {f: [] for f in FIELDS}
    cyss: dict[str, list[float]] = {m: [] for m in TARGET_CYS}
    for _ in range(n):
        idx = rng.integers(0, runs, runs).tolist()
        st = target_stats(summary, idx)
        losses.append(loss(st, wind_share))
        for f in FIELDS:
            if st["sr"][f] is not None:
                srs[f].append(st["sr"][f])
        for m in TARGET_CYS:
            if st["cys"][m] is not None:
                cyss[m].append(st["cys"][m])

    def sd(xs: Sequence[float]) -> float | None:
        return float(np.std(xs, ddof=1)) if len(xs) > 1 else None

    return {
        "loss_sd": sd(losses),
        "sr_sd": {f: sd(v) for f, v in srs.items()},
        "cys_sd": {m: sd(v) for m, v in cyss.items()},
    }


def near_best(trials: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The trials within ``NEAR_BEST_SD`` bootstrap sd of the best one's loss, and the spread of
    their settings (numbers: min and max; the air: the values seen)."""
    best = min(trials, key=lambda t: t["loss"])
    bound = best["loss"] + NEAR_BEST_SD * (best["loss_sd"] or 0.0)
    near = [t for t in trials if t["loss"] <= bound]
    spread: dict[str, Any] = {}
    for s in SPACE:
        vals = [t["params"][s.name] for t in near]
        spread[s.name] = sorted(set(vals)) if s.choices else [min(vals), max(vals)]
    return {
        "best": best["number"],
        "bound": bound,
        "trials": [t["number"] for t in near],
        "spread": spread,
    }


# -- the wind the robots meet (a world measure, as docs/world_sim.md's wind table) ----------


def wind_share(world: Mapping[str, ParamValue], seed: int, seconds: float = WIND_SECONDS) -> float:
    """Share of the wind speeds in 0.3-2.0 m/s at the grid points where c > 1 ppm, every fourth
    cycle over ``seconds`` of each field, pooled over M, S and N."""
    from services.world_sim.world import World

    lo, hi = WIND_BAND_M_S
    inside = total = 0
    for f in FIELDS:
        w = World(
            RunRequest(
                run=f"cal{f}", field=f, method="stay", n_robots=4, seed=seed, world=dict(world)
            )
        )
        w.reset()
        gx, gy = np.meshgrid(np.linspace(0.3, 6.7, 33), np.linspace(0.3, 4.7, 23))
        grid = (gx + 1j * gy).ravel()
        p = w.params
        for k in range(round(seconds / p.cycle_s)):
            if k % 4 == 0:
                at = grid[w.plume.concentration(grid) > 1.0]
                sp = np.abs(w.wind.velocity(at))
                inside += int(((sp >= lo) & (sp <= hi)).sum())
                total += len(sp)
            for _ in range(p.substeps):
                w.plume.step()
                w.wind.advance()
    return inside / total if total else 0.0


# -- the search (the shell: campaigns and an Optuna study) ----------------------------------


def _suggest(trial: Any) -> dict[str, ParamValue]:
    params: dict[str, ParamValue] = {}
    for s in SPACE:
        if s.choices:
            params[s.name] = trial.suggest_categorical(s.name, list(s.choices))
        else:
            params[s.name] = float(trial.suggest_float(s.name, s.low, s.high, step=s.step))
    return params


def _or_nan(x: float | None) -> float:
    return math.nan if x is None else x


def calibrate(
    out: Path,
    trials: int = 20,
    runs: int = 3,
    seed: int = 7000,
    workers: int = 2,
    sampler_seed: int = 0,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the search; write ``out/summary.json`` (the targets, every trial, the near-best set)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    t0 = time.perf_counter()
    done: list[dict[str, Any]] = []
    winds: dict[tuple[tuple[str, ParamValue], ...], float] = {}

    def objective(trial: Any) -> float:
        params = _suggest(trial)
        sets = sets_of(params)
        ov = from_sets(sets)
        wkey = tuple(sorted(ov.world.items()))
        if wkey not in winds:
            winds[wkey] = wind_share(ov.world, seed)
        ws = winds[wkey]
        ex = Execution(
            runs=runs, seed=seed, overrides=ov, transport="inproc", workers=workers,
            progress=progress, name=f"calibrate-{trial.number:03d}",
        )  # fmt: skip
        t_trial = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="cpt-calibrate-") as tmp:
            summary, _ = run_campaign(ex, FIELDS, METHODS, Path(tmp), title="calibration trial")
        st = target_stats(summary)
        row = {
            "number": trial.number,
            "params": params,
            "sr": st["sr"],
            "cys": st["cys"],
            "wind_share": ws,
            "terms": loss_terms(st, ws),
            "loss": loss(st, ws),
            **bootstrap(summary, ws, seed + trial.number),
            "wall_s": time.perf_counter() - t_trial,
        }
        done.append(row)
        log(
            f"trial {trial.number}: loss {row['loss']:.2f} (sd {_or_nan(row['loss_sd']):.2f}) "
            f"{' '.join(sets)} in {row['wall_s']:.0f} s"
        )
        return float(row["loss"])

    # The two default worlds' wind share, so the main campaigns (kinematic and CFD air, 30 runs)
    # can be scored by the same loss (docs/results.md section 11: which world is more faithful).
    defaults = {air: wind_share({"airflow": air}, seed) for air in ("kinematic", "cfd")}
    # Few trials fit the budget: 6 random ones, then TPE's proposals (its default waits for 10).
    startup = min(6, max(1, trials // 2))
    sampler = optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=startup)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    config = {
        "trials": trials,
        "runs": runs,
        "seed": seed,
        "seed_last": seed + runs - 1,
        "fields": list(FIELDS),
        "methods": list(METHODS),
        "workers": workers,
        "sampler": (
            f"optuna {optuna.__version__} TPESampler(seed={sampler_seed}, "
            f"n_startup_trials={startup})"
        ),
        "space": [s.__dict__ | {"choices": list(s.choices)} for s in SPACE],
        "units": {"sr": SR_UNIT, "cys": CYS_UNIT, "wind": WIND_UNIT},
        "wind_seconds": WIND_SECONDS,
    }
    out.mkdir(parents=True, exist_ok=True)

    def write() -> dict[str, Any]:
        """summary.json after every trial, so a search cut short keeps the trials it made."""
        summary = {
            "config": config | {"trials_done": len(done)},
            "targets": {"sr": TARGET_SR, "cys": TARGET_CYS, "wind_share_min": WIND_MAJORITY},
            "trials": done,
            "near_best": near_best(done) if done else None,
            "default_wind_share": defaults,
            "wall_s": time.perf_counter() - t0,
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
        return summary

    def after_trial(_study: Any, _trial: Any) -> None:
        write()

    if trials > 0:  # --trials 0: only the default worlds' wind share (the defaults table)
        study.optimize(objective, n_trials=trials, callbacks=[after_trial])
    summary = write()
    return summary
