"""The report of ``cpt reproduce``: our campaign and sweeps beside the paper's findings (SPEC 5).

Each finding of the paper is checked against our summary twice: on the point estimates, and on
the paired bootstrap differences over common seeds (a difference whose 95 % interval excludes 0).
With few runs most findings "cannot be told apart from noise": the report says so rather than
reading orderings into overlapping intervals.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from services.experiments.report import PAPER_CYS_MEAN_ALL_FIELDS, PAPER_RDO, PAPER_SR, fmt
from services.experiments.sweep import ALL_SWEEPS

PAPER_CHOSEN = {"lambda": 18, "delta": 0.5, "epsilon": 0.01, "gamma": 0.9, "alpha": 0.5}


def _sr(cells: list[dict[str, Any]], field: str, method: str) -> float | None:
    for c in cells:
        if c["field"] == field and c["method"] == method and "param" not in c:
            return c["sr"]  # type: ignore[no-any-return]
    return None


def _paired(summary: Mapping[str, Any], field: str, a: str, b: str) -> dict[str, Any] | None:
    for p in summary.get("paired", []):
        if p["field"] == field and p["a"] == a and p["b"] == b and "param" not in p:
            return p["sr"]  # type: ignore[no-any-return]
    return None


def _verdict(point: bool | None, sure: bool | None) -> str:
    if point is None:
        return "not measured"
    if not point:
        return "does not hold (point estimates)"
    return "holds, paired CI excludes 0" if sure else "holds in point estimates; within noise"


def _gt(x: float | None, y: float | None) -> bool | None:
    return None if x is None or y is None else x > y


def findings(summary: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(finding, our evidence, verdict) for each finding of SPEC 5 we can check automatically."""
    cells: list[dict[str, Any]] = summary["cells"]
    fields = [f for f in ("M", "S", "N") if any(c["field"] == f for c in cells)]
    rows: list[tuple[str, str, str]] = []
    # cVTF highest sr in every field
    best, sure = True, True
    ev = []
    for f in fields:
        others = [m for m in ("bus", "rbus", "vtf") if _sr(cells, f, m) is not None]
        c = _sr(cells, f, "cvtf")
        if c is None:
            best = False
            continue
        top = all(c > (_sr(cells, f, m) or 0.0) for m in others)
        best &= top
        for m in others:
            p = _paired(summary, f, "cvtf", m)
            sure &= bool(p and p["ci95_lo"] is not None and p["ci95_lo"] > 0)
        ev.append(f"{f}: cVTF {fmt(c, pct=True)} vs best other "
                  f"{fmt(max((_sr(cells, f, m) or 0.0) for m in others), pct=True)}")  # fmt: skip
    rows.append(("cVTF has the highest sr in every field", "; ".join(ev), _verdict(best, sure)))
    # BUS and rBUS alike
    ev, alike = [], True
    for f in fields:
        p = _paired(summary, f, "rbus", "bus")
        if p is None or p["diff"] is None:
            continue
        inside = p["ci95_lo"] <= 0 <= p["ci95_hi"]
        alike &= inside
        ev.append(f"{f}: rBUS−BUS {fmt(p['diff'], pct=True)} [{fmt(p['ci95_lo'], pct=True)}, "
                  f"{fmt(p['ci95_hi'], pct=True)}]")  # fmt: skip
    rows.append(("BUS and rBUS are alike", "; ".join(ev),
                 "holds (paired CI contains 0)" if ev and alike else
                 ("does not hold" if ev else "not measured")))  # fmt: skip
    # every method better in M than in S and N
    ok: bool | None = True
    ev = []
    for m in ("bus", "rbus", "vtf", "cvtf"):
        srs = {f: _sr(cells, f, m) for f in fields}
        if None in srs.values() or "M" not in srs:
            continue
        better = all((srs["M"] or 0) > (srs[f] or 0) for f in fields if f != "M")
        ok = bool(ok) and better
        ev.append(f"{m}: " + ", ".join(f"{f} {fmt(v, pct=True)}" for f, v in srs.items()))
    rows.append(("every method does better in M than in S and N", "; ".join(ev),
                 _verdict(ok if ev else None, None)))  # fmt: skip
    # VTF beats BUS and rBUS in S and N
    ev, point, sure = [], True, True
    for f in ("S", "N"):
        for b in ("bus", "rbus"):
            g = _gt(_sr(cells, f, "vtf"), _sr(cells, f, b))
            if g is None:
                continue
            point &= g
            p = _paired(summary, f, "vtf", b)
            sure &= bool(p and p["ci95_lo"] is not None and p["ci95_lo"] > 0)
            ev.append(f"{f}: VTF−{b} {fmt(p['diff'] if p else None, pct=True)}")
    rows.append(("VTF beats BUS and rBUS in S and N", "; ".join(ev),
                 _verdict(point if ev else None, sure)))  # fmt: skip
    # cys ordering
    means = {}
    for m in PAPER_CYS_MEAN_ALL_FIELDS:
        vals = [v for c in cells if c["method"] == m and "param" not in c
                for v in c["cys_per_run"] if v is not None]  # fmt: skip
        means[m] = sum(vals) / len(vals) if vals else None
    order = ("cvtf", "vtf", "rbus", "bus")
    have = all(means[m] is not None for m in order)
    holds = have and all((means[a] or 0) < (means[b] or 0) for a, b in itertools.pairwise(order))
    rows.append(("mean cys over fields: cVTF < VTF < rBUS < BUS (7.36, 8.02, 8.39, 8.96)",
                 ", ".join(f"{m} {fmt(v)}" for m, v in means.items()),
                 _verdict(holds if have else None, None)))  # fmt: skip
    # rdo: learners above baselines
    ev, point = [], True
    for f in fields:
        r = {m: next((c["rdo_mean"] for c in cells if c["field"] == f and c["method"] == m
                      and "param" not in c), None) for m in ("bus", "rbus", "vtf", "cvtf")}  # fmt: skip
        if None in r.values():
            continue
        point &= min(r["vtf"], r["cvtf"]) > max(r["bus"], r["rbus"])  # type: ignore[operator,type-var]
        ev.append(f"{f}: " + ", ".join(f"{m} {fmt(v, 3)}" for m, v in r.items()))
    rows.append(("rdo of VTF and cVTF above BUS and rBUS (Table 1)", "; ".join(ev),
                 _verdict(point if ev else None, None)))  # fmt: skip
    return rows


def _sweep_lines(param: str, summary: Mapping[str, Any]) -> list[str]:
    spec = next(s for s in ALL_SWEEPS if s.param == param)
    chosen = f"; the paper chose {PAPER_CHOSEN[param]}" if param in PAPER_CHOSEN else ""
    lines = [f"### {param} ({spec.figure}{chosen})", "",
             "| value | field | method | sr (succ/total) | sr 95 % CI | cys mean | greedy share |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in summary["cells"]:
        ci = c["sr_ci95"]
        lines.append(f"| {c['value']} | {c['field']} | {c['method']} | {fmt(c['sr'], pct=True)} "
                     f"({c['successes']}/{c['trackouts']}) | "
                     f"{'–' if ci is None else f'{100 * ci[0]:.1f}–{100 * ci[1]:.1f} %'} | "
                     f"{fmt(c['cys_mean'])} | {fmt(c['greedy_share'], pct=True)} |")  # fmt: skip
    lines += ["", f"![sweep {param}](sweep_{param}/figures/sweep_{param}.png)", ""]
    return lines


def write_reproduction(out: Path, campaign: Mapping[str, Any], sweeps: Mapping[str, Mapping[str, Any]],
                       wall_s: float) -> None:  # fmt: skip
    cfg = campaign["config"]
    lines = ["# Reproduction of the paper's evaluation (simulation)", "",
             f"Campaign: fields {', '.join(cfg['fields'])} x methods {', '.join(cfg['methods'])} x "
             f"{cfg['runs']} runs (seeds {cfg['seed']}..{cfg['seed'] + cfg['runs'] - 1}); sweeps in "
             f"field S. Transport {cfg['transport']}, total wall time {wall_s:.0f} s. The paper ran 10 "
             "real-robot runs per cell; with few runs per cell most differences are within noise, "
             "so each finding below is judged on paired bootstrap differences over common seeds.", "",
             "Settings: `" + json.dumps(cfg["overrides"]) + "`", "",
             "## The paper's findings (SPEC 5) against ours", "",
             "| finding | ours | verdict |", "|---|---|---|"]  # fmt: skip
    lines += [f"| {a} | {b} | {c} |" for a, b, c in findings(campaign)]
    lines += ["", "## sr beside the paper's (controls and variants of SPEC 3.7 included)", "",
              "| field | method | ours (succ/total) | 95 % CI | greedy share | paper |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for c in campaign["cells"]:
        ci = c["sr_ci95"]
        lines.append(f"| {c['field']} | {c['method']} | {fmt(c['sr'], pct=True)} "
                     f"({c['successes']}/{c['trackouts']}) | "
                     f"{'–' if ci is None else f'{100 * ci[0]:.1f}–{100 * ci[1]:.1f} %'} | "
                     f"{fmt(c['greedy_share'], pct=True)} | "
                     f"{fmt(PAPER_SR.get((c['field'], c['method'])), pct=True)} |")  # fmt: skip
    lines += ["", "Greedy share: the fraction of a learning method's Track-Outs whose heading came "
              "from the epsilon-greedy branch; the rest were uniformly random because fewer than "
              "min_nearby VTs lay near the Track-Out's start (SPEC 3.5). Where it is near 0, VTF and "
              "cVTF are a random bias, and any difference to BUS is the bias distribution's, not "
              "learning's."]  # fmt: skip
    lines += ["", "## rdo beside Table 1", "", "| field | method | ours (mean / median) | left out | paper |",
              "|---|---|---|---|---|"]  # fmt: skip
    for c in campaign["cells"]:
        if (c["field"], c["method"]) in PAPER_RDO:
            lines.append(f"| {c['field']} | {c['method']} | {fmt(c['rdo_mean'], 3)} / "
                         f"{fmt(c['rdo_median'], 3)} | {fmt(c['rdo_left_out_share'], pct=True)} | "
                         f"{PAPER_RDO[(c['field'], c['method'])]:.3f} |")  # fmt: skip
    lines += ["", "Full tables, paired differences, controls (stay) and variants (vtf+, cvtf+): "
              "[campaign/report.md](campaign/report.md).", "",
              "![sr](campaign/figures/sr.png)", "", "![cys](campaign/figures/cys.png)", ""]  # fmt: skip
    if sweeps:
        lines += ["## Parameter sweeps (Figs. 9 to 11, then what decides the outcome)", ""]
        for param, s in sweeps.items():
            lines += _sweep_lines(param, s)
    (out / "report.md").write_text("\n".join(lines))
    (out / "reproduction.json").write_text(json.dumps(
        {"campaign": "campaign/summary.json", "sweeps": {p: f"sweep_{p}/summary.json" for p in sweeps},
         "findings": [{"finding": a, "ours": b, "verdict": c} for a, b, c in findings(campaign)],
         "wall_s": wall_s}, indent=2))  # fmt: skip
