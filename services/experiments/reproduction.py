"""The report of ``cpt reproduce``: our campaign and sweeps beside the paper's findings (design §5).

Each finding of the paper is judged by ``findings.py`` (the engine the study's tables use too) on
paired bootstrap differences over common seeds: it holds when every comparison's 95 % interval
lies above 0. With few runs most findings "cannot be told apart from noise": the report says so
rather than reading orderings into overlapping intervals.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from services.experiments.findings import findings
from services.experiments.report import PAPER_RDO, PAPER_SR
from services.experiments.sweep import ALL_SWEEPS
from services.experiments.text import ci_text, fmt

PAPER_CHOSEN = {"lambda": 18, "delta": 0.5, "epsilon": 0.01, "gamma": 0.9, "alpha": 0.5}


def finding_rows(summary: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(finding, our evidence, verdict) of each finding, judged by the one engine (findings.py)."""
    return [
        (f.claim, "; ".join(c.text() for c in f.comparisons), f.verdict) for f in findings(summary)
    ]


def _sweep_lines(param: str, summary: Mapping[str, Any]) -> list[str]:
    spec = next(s for s in ALL_SWEEPS if s.param == param)
    chosen = f"; the paper chose {PAPER_CHOSEN[param]}" if param in PAPER_CHOSEN else ""
    lines = [
        f"### {param} ({spec.figure}{chosen})",
        "",
        "| value | field | method | sr (succ/total) | sr 95 % CI | cys mean | greedy share |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in summary["cells"]:
        ci = c["sr_ci95"]
        lines.append(
            f"| {c['value']} | {c['field']} | {c['method']} | {fmt(c['sr'], pct=True)} "
            f"({c['successes']}/{c['trackouts']}) | "
            f"{ci_text(ci)} | "
            f"{fmt(c['cys_mean'])} | {fmt(c['greedy_share'], pct=True)} |"
        )
    lines += ["", f"![sweep {param}](sweep_{param}/figures/sweep_{param}.png)", ""]
    return lines


def write_reproduction(
    out: Path, campaign: Mapping[str, Any], sweeps: Mapping[str, Mapping[str, Any]], wall_s: float
) -> None:
    cfg = campaign["config"]
    lines = [
        "# Reproduction of the paper's evaluation (simulation)",
        "",
        f"Campaign: fields {', '.join(cfg['fields'])} x methods {', '.join(cfg['methods'])} x "
        f"{cfg['runs']} runs (seeds {cfg['seed']}..{cfg['seed'] + cfg['runs'] - 1}); sweeps in "
        f"field S. Transport {cfg['transport']}, total wall time {wall_s:.0f} s. The paper ran 10 "
        "real-robot runs per cell; with few runs per cell most differences are within noise, "
        "so each finding below is judged on paired bootstrap differences over common seeds.",
        "",
        "Settings: `" + json.dumps(cfg["overrides"]) + "`",
        "",
        "## The paper's findings (design §5) against ours",
        "",
        "| finding | ours | verdict |",
        "|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in finding_rows(campaign)]
    lines += [
        "",
        "## sr beside the paper's (controls and variants of design §3.7 included)",
        "",
        "| field | method | ours (succ/total) | 95 % CI | greedy share | paper |",
        "|---|---|---|---|---|---|",
    ]
    for c in campaign["cells"]:
        ci = c["sr_ci95"]
        lines.append(
            f"| {c['field']} | {c['method']} | {fmt(c['sr'], pct=True)} "
            f"({c['successes']}/{c['trackouts']}) | "
            f"{ci_text(ci)} | "
            f"{fmt(c['greedy_share'], pct=True)} | "
            f"{fmt(PAPER_SR.get((c['field'], c['method'])), pct=True)} |"
        )
    lines += [
        "",
        "Greedy share: the fraction of a learning method's Track-Outs whose heading came "
        "from the epsilon-greedy branch; the rest were uniformly random because fewer than "
        "min_nearby VTs lay near the Track-Out's start (design §3.5). Where it is near 0, VTF and "
        "cVTF are a random bias, and any difference to BUS is the bias distribution's, not "
        "learning's.",
    ]
    lines += [
        "",
        "## rdo beside Table 1",
        "",
        "| field | method | ours (mean / median) | left out | paper |",
        "|---|---|---|---|---|",
    ]
    for c in campaign["cells"]:
        if (c["field"], c["method"]) in PAPER_RDO:
            lines.append(
                f"| {c['field']} | {c['method']} | {fmt(c['rdo_mean'], 3)} / "
                f"{fmt(c['rdo_median'], 3)} | {fmt(c['rdo_left_out_share'], pct=True)} | "
                f"{PAPER_RDO[(c['field'], c['method'])]:.3f} |"
            )
    lines += [
        "",
        "Full tables, paired differences, controls (stay) and variants (vtf+, cvtf+): "
        "[campaign/report.md](campaign/report.md).",
        "",
        "![sr](campaign/figures/sr.png)",
        "",
        "![cys](campaign/figures/cys.png)",
        "",
    ]
    if sweeps:
        lines += ["## Parameter sweeps (Figs. 9 to 11, then what decides the outcome)", ""]
        for param, s in sweeps.items():
            lines += _sweep_lines(param, s)
    (out / "report.md").write_text("\n".join(lines))
    (out / "reproduction.json").write_text(
        json.dumps(
            {
                "campaign": "campaign/summary.json",
                "sweeps": {p: f"sweep_{p}/summary.json" for p in sweeps},
                "findings": [
                    {"finding": a, "ours": b, "verdict": c} for a, b, c in finding_rows(campaign)
                ],
                "wall_s": wall_s,
            },
            indent=2,
        )
    )
