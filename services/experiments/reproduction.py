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
from typing import Any, cast

from protocol.messages import Method
from services.experiments.findings import findings, sr_diff
from services.experiments.report import PAPER_RDO, PAPER_SR
from services.experiments.sweep import ALL_SWEEPS
from services.experiments.text import ci_text, fmt

# The project's shared learner and its frozen ablation (docs/results.md section 9; plug-in
# methods, design §6.3, so not in the built-in Method literal).
LEARNER_METHODS = cast("tuple[Method, ...]", ("cvtf-ctx", "cvtf-ctx-frozen"))
LEARNER_AGAINST = ("bus", "rbus", "cvtf", "stay")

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


def learner_lines(campaign: Mapping[str, Any], learner: Mapping[str, Any]) -> list[str]:
    """The shared learner with fleet memory beside the paper's methods, on the same seeds: its
    sr and its frozen form's, and its paired differences to BUS, rBUS, cVTF and stay."""
    cells = [*campaign["cells"], *learner["cells"]]
    seed = int(campaign["config"]["seed"])
    by = {(c["field"], c["method"]): c for c in cells}
    cfg = learner["config"]
    lines = [
        "## The shared learner with fleet memory (ours, not the paper's)",
        "",
        "The paper's VTF and cVTF never reach their greedy branch in runs this short (greedy "
        "share above: a random bias), so they cannot show learning. The project's answer is "
        "cvtf-ctx: a shared VT database kept from run to run (fleet memory), a state that sees "
        "the plume's phase (psi_L and the wind's turn since the last detection), every Track-Out "
        "stored with reward 0 or 1 (docs/results.md section 9). Here it ran "
        + (
            f"one sequence of {cfg['sequence']} runs"
            if cfg.get("sequence")
            else "one run (no memory to carry over)"
        )
        + " per field on the campaign's seeds, beside its frozen form "
        "(the same method writing nothing: a random bias). At this size the differences are "
        "rough; the verdict, on held-out seeds with a Holm correction, in kinematic and in CFD "
        "air, is docs/results.md sections 9.5 and 10.4.",
        "",
        "| field | " + " | ".join(LEARNER_METHODS) + " | "
        + " | ".join(f"cvtf-ctx − {b} (pt, 95 % CI)" for b in LEARNER_AGAINST) + " |",
        "|---|" + "---|" * (len(LEARNER_METHODS) + len(LEARNER_AGAINST)),
    ]  # fmt: skip
    for f in [x for x in campaign["config"]["fields"] if (x, LEARNER_METHODS[0]) in by]:
        srs = [
            f"{fmt(by[(f, m)]['sr'], pct=True)} ({by[(f, m)]['successes']}/"
            f"{by[(f, m)]['trackouts']})"
            for m in LEARNER_METHODS
        ]
        diffs = []
        for b in LEARNER_AGAINST:
            if (f, b) not in by:
                diffs.append("–")
                continue
            d = sr_diff(cells, f, LEARNER_METHODS[0], f, b, seed)
            diffs.append(
                "–"
                if d.diff is None
                else f"{100 * d.diff:+.1f} [{100 * (d.lo or 0.0):+.1f}, {100 * (d.hi or 0.0):+.1f}]"
            )
        lines.append(f"| {f} | " + " | ".join(srs + diffs) + " |")
    return [*lines, "", "Its cells: [learner/report.md](learner/report.md).", ""]


def write_reproduction(
    out: Path,
    campaign: Mapping[str, Any],
    sweeps: Mapping[str, Mapping[str, Any]],
    wall_s: float,
    learner: Mapping[str, Any] | None = None,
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
    if learner is not None:
        lines += learner_lines(campaign, learner)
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
                **({"learner": "learner/summary.json"} if learner is not None else {}),
                "findings": [
                    {"finding": a, "ours": b, "verdict": c} for a, b, c in finding_rows(campaign)
                ],
                "wall_s": wall_s,
            },
            indent=2,
        )
    )
