"""The calibration's tables (docs/results.md section 11), from committed files alone:
``calibration/summary.json`` (``cpt calibrate``, services/experiments/calibration.py) and the
held-out campaign in the calibrated world, ``heldout_calibrated/summary.json``."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from services.experiments.calibration import CYS_UNIT, SR_UNIT, loss_terms, target_stats
from services.experiments.study.airs import findings_beside, load
from services.experiments.text import fmt

CALIBRATION = "calibration"
HELDOUT = "heldout_calibrated"
TOP = 10


def _sd(x: float | None, digits: int, pct: bool = False) -> str:
    if x is None:
        return "–"
    return f"{100 * x:.1f} pt" if pct else f"{x:.{digits}f}"


def fit_table(cal: Mapping[str, Any]) -> list[str]:
    """Each target, the best trial's value (± its bootstrap sd) and its error in the loss's unit."""
    best = cal["trials"][cal["near_best"]["best"]]
    t = cal["targets"]
    lines = [
        "| target | paper | best trial (± bootstrap sd) | error in units | loss term |",
        "|---|---|---|---|---|",
    ]
    units = cal["config"]["units"]
    for f in ("M", "S", "N"):
        target, v = t["sr"][f], best["sr"][f]
        err = "–" if v is None else f"{(v - target) / units['sr']:+.2f}"
        lines.append(
            f"| cVTF sr in {f} | {fmt(target, pct=True)} | {fmt(v, pct=True)} "
            f"(± {_sd(best['sr_sd'][f], 1, pct=True)}) | {err} | {best['terms'][f'sr {f}']:.2f} |"
        )
    for m in ("bus", "rbus", "vtf", "cvtf"):
        target, v = t["cys"][m], best["cys"][m]
        err = "–" if v is None else f"{(v - target) / units['cys']:+.2f}"
        lines.append(
            f"| mean cys of {m} | {target:.2f} | {fmt(v)} (± {_sd(best['cys_sd'][m], 2)}) | "
            f"{err} | {best['terms'][f'cys {m}']:.2f} |"
        )
    lines.append(
        f"| wind speeds where the plume is, share in 0.3-2.0 m/s | at least "
        f'{fmt(t["wind_share_min"], pct=True)} ("the majority") | '
        f"{fmt(best['wind_share'], pct=True)} | – | {best['terms']['wind']:.2f} |"
    )
    sd = best["loss_sd"]
    lines.append(
        f"| **loss** (sum of the terms) | 0 | **{best['loss']:.2f}** (± {_sd(sd, 2)}) | | |"
    )
    return lines


def spread_table(cal: Mapping[str, Any]) -> list[str]:
    """Each free setting: its range, the best trial's value and the near-best set's spread."""
    best = cal["trials"][cal["near_best"]["best"]]
    near = cal["near_best"]
    lines = [
        f"| setting | searched | best trial ({best['number']}) | near-best trials "
        f"({len(near['trials'])}, loss ≤ {near['bound']:.2f}) |",
        "|---|---|---|---|",
    ]
    for s in cal["config"]["space"]:
        name = s["name"]
        searched = (
            ", ".join(s["choices"])
            if s["choices"]
            else f"{s['low']:g} to {s['high']:g} by {s['step']:g}"
        )
        sp = near["spread"][name]
        spread = (
            ", ".join(str(v) for v in sp)
            if s["choices"]
            else (f"{sp[0]:g}" if sp[0] == sp[1] else f"{sp[0]:g} to {sp[1]:g}")
        )
        lines.append(f"| `{name}` ({s['why']}) | {searched} | {best['params'][name]} | {spread} |")
    return lines


def trials_table(cal: Mapping[str, Any], top: int = TOP) -> list[str]:
    """The ``top`` trials by loss, with their settings and target statistics."""
    names = [s["name"] for s in cal["config"]["space"]]
    rows = sorted(cal["trials"], key=lambda t: t["loss"])[:top]
    lines = [
        "| trial | " + " | ".join(f"`{n}`" for n in names) + " | cVTF sr M / S / N | cys "
        "bus / rbus / cvtf | wind share | loss (± sd) |",
        "|---|" + "---|" * (len(names) + 4),
    ]
    for t in rows:
        sr = " / ".join(fmt(t["sr"][f], pct=True) for f in ("M", "S", "N"))
        cys = " / ".join(fmt(t["cys"][m]) for m in ("bus", "rbus", "cvtf"))
        lines.append(
            f"| {t['number']} | "
            + " | ".join(str(t["params"][n]) for n in names)
            + f" | {sr} | {cys} | {fmt(t['wind_share'], pct=True)} | {t['loss']:.2f} "
            f"(± {_sd(t['loss_sd'], 2)}) |"
        )
    return lines


def heldout_lines(
    held: Mapping[str, Any], head: str, row: Callable[[Mapping[str, Any]], str]
) -> list[str]:
    """The held-out campaign's command and table (``head`` and ``row``: tables.MAIN_HEAD and
    tables.main_row, passed in since that module renders these blocks)."""
    cfg = held["config"]
    sets = "".join(
        f" --set {k}={v}"
        for g in ("request", "params", "world")
        for k, v in cfg["overrides"].get(g, {}).items()
    )
    return [
        f"Command: `cpt campaign --fields {','.join(cfg['fields'])} --methods "
        f"{','.join(cfg['methods'])} --runs {cfg['runs']} --seed {cfg['seed']} --transport "
        f"{cfg['transport']} --workers {cfg['workers']}{sets} --name {cfg['name']} "
        f"--out docs/results/{HELDOUT}`.",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
        *(row(c) for c in held["cells"]),
    ]


def defaults_table(worlds: Mapping[str, tuple[Mapping[str, Any], float]]) -> list[str]:
    """The calibration's loss of whole campaigns (``worlds``: label -> a summary with BUS, rBUS
    and cVTF in M, S, N, and its world's wind share), each target's term beside."""
    names = ("sr M", "sr S", "sr N", "cys bus", "cys rbus", "cys vtf", "cys cvtf", "wind")
    lines = [
        "| world | runs | wind share in 0.3-2.0 m/s | " + " | ".join(names) + " | loss |",
        "|---|---|---|" + "---|" * (len(names) + 1),
    ]
    for label, (s, wind) in worlds.items():
        terms = loss_terms(target_stats(s), wind)
        lines.append(
            f"| {label} | {s['config']['runs']} | {fmt(wind, pct=True)} | "
            + " | ".join(f"{terms[n]:.2f}" for n in names)
            + f" | **{sum(terms.values()):.2f}** |"
        )
    lines += [
        "",
        f"(Each term is the squared error in units of {100 * SR_UNIT:.0f} points of sr or "
        f"{CYS_UNIT} cycles of cys; the wind term is zero when most wind speeds where the plume "
        "is lie in 0.3-2.0 m/s.)",
    ]
    return lines


def blocks(out: Path, head: str, row: Callable[[Mapping[str, Any]], str]) -> dict[str, list[str]]:
    got: dict[str, list[str]] = {}
    cal = load(out / CALIBRATION / "summary.json")
    if cal is not None and cal["trials"]:
        c = cal["config"]
        got["calibration_fit"] = [
            f"Command: `cpt calibrate --out docs/results/{CALIBRATION} --trials {c['trials']} "
            f"--runs {c['runs']} --seed {c['seed']} --workers {c['workers']}` "
            f"({c.get('trials_done', c['trials'])} of {c['trials']} trials done; {c['sampler']}; "
            f"development seeds {c['seed']} to {c['seed_last']}, the same for every trial; "
            f"{cal['wall_s']:.0f} s wall).",
            "",
            *fit_table(cal),
        ]
        got["calibration_spread"] = spread_table(cal)
        got["calibration_trials"] = trials_table(cal)
    if cal is not None:
        wind = cal["default_wind_share"]
        best = cal["trials"][cal["near_best"]["best"]] if cal["trials"] else None
        best_wind = None if best is None else best["wind_share"]
        worlds = {
            label: (w, ws)
            for label, w, ws in (
                (
                    "kinematic air, defaults (main)",
                    load(out / "main" / "summary.json"),
                    wind["kinematic"],
                ),
                (
                    "CFD air, defaults (main_cfd)",
                    load(out / "main_cfd" / "summary.json"),
                    wind["cfd"],
                ),
                ("calibrated world, held out", load(out / HELDOUT / "summary.json"), best_wind),
            )
            if w is not None and ws is not None
        }
        if worlds:
            c = cal["config"]
            got["calibration_defaults"] = [
                f"Wind shares: `cpt calibrate --out docs/results/{CALIBRATION} --trials "
                f"{c['trials']} --seed {c['seed']}` (seed {c['seed']}, {c['wind_seconds']:g} "
                "simulated s per field, pooled over M, S and N).",
                "",
                *defaults_table(worlds),
            ]
    held = load(out / HELDOUT / "summary.json")
    if held is not None:
        got["calibration_heldout"] = heldout_lines(held, head, row)
        columns = [
            (label, s)
            for label, s in (
                ("kinematic air (main)", load(out / "main" / "summary.json")),
                ("CFD air (main_cfd)", load(out / "main_cfd" / "summary.json")),
                ("calibrated world, held out", held),
            )
            if s is not None
        ]
        got["calibration_findings"] = findings_beside(columns)
    return got
