"""A campaign's or a sweep's output directory: summary.json, trackouts.csv, report.md, figures/.

report.md sets our figures beside the paper's (design §5, real robots, 10 runs per cell): sr per
field and method with bootstrap intervals, cys mean and median, the rdo table in the layout of the
paper's Table 1, the greedy share, and paired differences on common seeds.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from services.experiments import figures
from services.experiments.text import ci_text, fmt
from services.tracker.metrics import trackout_rdo
from services.tracker.records import RunResult

# design §5: what the paper reports (fractions, cycles, ratios).
PAPER_SR = {("M", "cvtf"): 0.5857, ("S", "cvtf"): 0.4891, ("N", "cvtf"): 0.5013}
PAPER_CYS_MEAN_ALL_FIELDS = {"bus": 8.96, "rbus": 8.39, "vtf": 8.02, "cvtf": 7.36}
PAPER_RDO = {
    ("M", "bus"): 1.0162, ("M", "rbus"): 1.0178, ("M", "vtf"): 1.2474, ("M", "cvtf"): 1.2647,
    ("S", "bus"): 1.0116, ("S", "rbus"): 1.0184, ("S", "vtf"): 1.4782, ("S", "cvtf"): 1.5280,
    ("N", "bus"): 1.0201, ("N", "rbus"): 1.0193, ("N", "vtf"): 1.6045, ("N", "cvtf"): 1.6893,
}  # fmt: skip
PAPER_FINDINGS = (
    "cVTF has the highest sr in every field",
    "BUS and rBUS are alike",
    "every method does better in M than in S and N",
    "VTF beats BUS and rBUS in S and N",
    "mean cys: cVTF < VTF < rBUS < BUS",
    "rdo: BUS and rBUS about 1.01-1.02; VTF and cVTF higher, and higher in S and N than in M",
)

TRACKOUT_COLUMNS = (
    "run",
    "field",
    "method",
    "seed",
    "param",
    "value",
    "robot",
    "index",
    "k_start",
    "k_end",
    "outcome",
    "t_l",
    "bias_deg",
    "branch",
    "sign_flips",
    "start_x",
    "start_y",
    "end_x",
    "end_y",
    "source_dist_start_m",
    "source_dist_end_m",
    "rdo",
    "psi_l_deg",
    "n_nearby",
    "q_chosen",
    "stored",
)


def write_trackouts_csv(
    path: Path, results: Sequence[RunResult], labels: Mapping[str, tuple[str, object]] | None = None
) -> None:
    """One row per Track-Out of every run; ``labels[run] = (param, value)`` in a sweep."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRACKOUT_COLUMNS)
        for res in results:
            param, value = (labels or {}).get(res.run, ("", ""))
            req = res.request
            for r in res.trackouts:
                rdo = trackout_rdo(r) if r.outcome == "success" else None
                w.writerow(
                    [
                        req.run,
                        req.field,
                        req.method,
                        req.seed,
                        param,
                        value,
                        r.robot,
                        r.index,
                        r.k_start,
                        r.k_end,
                        r.outcome,
                        r.t_l,
                        f"{math.degrees(r.bias_rad):.3f}",
                        r.branch,
                        r.sign_flips,
                        f"{r.start.x:.4f}",
                        f"{r.start.y:.4f}",
                        f"{r.end.x:.4f}",
                        f"{r.end.y:.4f}",
                        f"{r.source_dist_start_m:.4f}",
                        f"{r.source_dist_end_m:.4f}",
                        "" if rdo is None else f"{rdo:.4f}",
                        f"{math.degrees(r.psi_l_rad):.3f}",
                        r.n_nearby,
                        f"{r.q_chosen:.5f}",
                        int(r.stored),
                    ]
                )


def write_summary(path: Path, summary: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2, sort_keys=False, allow_nan=False) + "\n")


def typical_run(results: Sequence[RunResult]) -> RunResult:
    """The run whose sr is nearest its cell's pooled sr (ties: the lowest seed)."""
    ms = [r.metrics() for r in results]
    total = sum(m.trackouts for m in ms)
    pooled = sum(m.successes for m in ms) / total if total else 0.0
    return min(results, key=lambda r: (abs((r.metrics().sr or 0.0) - pooled), r.request.seed))


def _cell_table(cells: Sequence[Mapping[str, Any]], sweep: bool) -> list[str]:
    head = (
        "| "
        + ("param | value | " if sweep else "")
        + (
            "field | method | runs | sr (succ/total) | sr 95 % CI | paper sr | cys mean | cys median "
            "| rdo mean | rdo median | rdo left out | greedy share | cut | timeouts | collisions |"
        )
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for c in cells:
        ci = c.get("sr_ci95")
        paper = PAPER_SR.get((c["field"], c["method"]))
        pre = f"| {c['param']} | {c['value']} " if sweep else ""
        lines.append(
            f"{pre}| {c['field']} | {c['method']} | {c['runs']} | {fmt(c['sr'], pct=True)} "
            f"({c['successes']}/{c['trackouts']}) | "
            f"{ci_text(ci)} | "
            f"{fmt(paper, pct=True)} | {fmt(c['cys_mean'])} | {fmt(c['cys_median'])} | "
            f"{fmt(c['rdo_mean'], 3)} | {fmt(c['rdo_median'], 3)} | "
            f"{fmt(c['rdo_left_out_share'], pct=True)} | {fmt(c['greedy_share'], pct=True)} | "
            f"{c['cut']} | {c['timeouts']} | {c['collisions']} |"
        )
    return lines


def _rdo_table(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    """Table 1's layout: fields as rows, methods as columns, ours (paper's) in each cell."""
    methods = figures._ordered([c["method"] for c in cells], figures.METHOD_ORDER)
    fields = figures._ordered([c["field"] for c in cells], figures.FIELD_ORDER)
    by = {(c["field"], c["method"]): c for c in cells}
    lines = ["| | " + " | ".join(figures.METHOD_LABEL.get(m, m) for m in methods) + " |"]
    lines.append("|---|" + "---|" * len(methods))
    for f in fields:
        row = [f"{f} group"]
        for m in methods:
            c = by.get((f, m))
            ours = fmt(c["rdo_mean"], 3) if c else "–"
            paper = PAPER_RDO.get((f, m))
            row.append(ours + (f" ({paper:.3f})" if paper is not None else ""))
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _paired_table(paired: Sequence[Mapping[str, Any]]) -> list[str]:
    if not paired:
        return []
    lines = [
        "| field | A − B | seeds | Δsr | Δsr 95 % CI | P(Δsr ≤ 0) | Δcys | Δcys 95 % CI |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in paired:
        sr, cys = p["sr"], p["cys"]
        tag = f" ({p['param']}={p['value']})" if "param" in p else ""
        lines.append(
            f"| {p['field']}{tag} | {p['a']} − {p['b']} | {p['seeds']} | {fmt(sr['diff'], pct=True)} | "
            f"{ci_text((sr['ci95_lo'], sr['ci95_hi']), style='span')} | {fmt(sr['p_le_0'])} | "
            f"{fmt(cys['diff'])} | {ci_text((cys['ci95_lo'], cys['ci95_hi']), pct=False, style='span')} |"
        )
    return lines


def report_lines(summary: Mapping[str, Any], figure_names: Sequence[str], title: str) -> list[str]:
    cells = summary["cells"]
    sweep = any("param" in c for c in cells)
    cfg = summary["config"]
    lines = [
        f"# {title}",
        "",
        "Configuration (every setting that differs from the defaults):",
        "",
        "```json",
        json.dumps(cfg, indent=2, default=str),
        "```",
        "",
        f"Wall time {summary['wall_s']:.1f} s; mean per run {fmt(summary.get('run_wall_s_mean'))} s.",
        "",
        "## Cells",
        "",
        *_cell_table(cells, sweep),
        "",
    ]
    lines += [
        "sr pools the cell's completed Track-Outs (cut ones excluded); the interval resamples runs. "
        "cys is per run (mean T_L at re-contact), mean and median over runs. rdo leaves out "
        "Track-Outs that end < 2 cm closer to the source (share in 'rdo left out'); rdo mean is the "
        "mean of per-run means, rdo median is over Track-Outs. Greedy share: VTF-family Track-Outs "
        "whose heading the epsilon-greedy branch chose (the rest were random: too few VTs nearby).",
        "",
    ]
    if not sweep:
        lines += [
            "## rdo (Table 1 layout; the paper's value in brackets)",
            "",
            *_rdo_table(cells),
            "",
        ]
        means = {}
        for m in PAPER_CYS_MEAN_ALL_FIELDS:
            vals = [v for c in cells if c["method"] == m for v in c["cys_per_run"] if v is not None]
            means[m] = sum(vals) / len(vals) if vals else None
        lines += ["## cys over all fields", "", "| method | ours | paper |", "|---|---|---|"]
        lines += [
            f"| {m} | {fmt(means[m])} | {p:.2f} |" for m, p in PAPER_CYS_MEAN_ALL_FIELDS.items()
        ]
        lines += ["", "## The paper's findings (design §5) to check against the figures", ""]
        lines += [f"- {f}" for f in PAPER_FINDINGS]
        lines.append("")
    if summary.get("paired"):
        lines += [
            "## Paired differences on common seeds",
            "",
            *_paired_table(summary["paired"]),
            "",
        ]
    if figure_names:
        lines += ["## Figures", ""] + [f"![{n}](figures/{n})" for n in figure_names] + [""]
    return lines


def write_outputs(
    out: Path,
    summary: Mapping[str, Any],
    results: Sequence[RunResult],
    *,
    labels: Mapping[str, tuple[str, object]] | None = None,
    title: str = "Campaign",
    trajectories: bool = True,
) -> None:
    """summary.json, trackouts.csv, figures/*.png and report.md under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_summary(out / "summary.json", summary)
    write_trackouts_csv(out / "trackouts.csv", results, labels)
    cells = summary["cells"]
    fig_dir = out / "figures"
    names: list[str] = []
    sweep_params = sorted({c["param"] for c in cells if "param" in c})
    if sweep_params:
        for p in sweep_params:
            figures.sweep_bars(
                [c for c in cells if c.get("param") == p], fig_dir / f"sweep_{p}.png", p
            )
            names.append(f"sweep_{p}.png")
    elif cells:
        figures.sr_bars(cells, fig_dir / "sr.png")
        figures.cys_boxes(cells, fig_dir / "cys.png")
        names += ["sr.png", "cys.png"]
    if trajectories and not sweep_params:
        by_cell: dict[tuple[str, str], list[RunResult]] = {}
        for r in results:
            by_cell.setdefault((r.request.field, r.request.method), []).append(r)
        for (f, m), rs in sorted(by_cell.items()):
            name = f"trajectory_{f}_{m.replace('+', 'p')}.png"
            figures.trajectory(typical_run(rs), fig_dir / name)
            names.append(name)
    (out / "report.md").write_text("\n".join(report_lines(summary, names, title)))
