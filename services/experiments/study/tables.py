"""The study's tables, rendered from the committed summary.json / study.json files alone.

``render(out, plan, runs, sweep_runs, workers)`` returns named blocks of Markdown; ``write`` puts
them all into ``<out>/tables.md`` and replaces each block ``<!-- study:NAME -->`` ...
``<!-- /study:NAME -->`` in the report (docs/results.md), and each inline quote
``<!-- n:NAME -->...<!-- /n -->`` from ``quotes.quotes``, so no number in the report is typed by
hand (tests/unit/test_results_report.py re-renders the whole report and compares). The main table's row format is fixed (``main_row``): tests/unit/test_results_report.py
parses it back and checks it against docs/results/main/summary.json.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import services.experiments.study.arithmetic as arithmetic
from services.experiments.figures import METHOD_LABEL
from services.experiments.findings import findings
from services.experiments.report import PAPER_CYS_MEAN_ALL_FIELDS, PAPER_RDO, PAPER_SR
from services.experiments.study.parts import Part
from services.experiments.text import ci_text, fmt, points

MAIN_HEAD = (
    "| field | method | runs | sr (succ/total) | sr 95 % CI | paper sr | cys mean | cys median "
    "| rdo mean | rdo median | rdo left out | greedy share | cut | timeouts | collisions |"
)
KEY_PAIRS = (
    ("cvtf", "bus"), ("vtf", "bus"), ("cvtf", "vtf"), ("rbus", "bus"), ("bus", "stay"),
    ("rbus", "stay"), ("vtf", "stay"), ("cvtf", "stay"), ("vtf+", "stay"), ("cvtf+", "stay"),
    ("cvtf+", "bus"), ("cvtf+", "cvtf"), ("vtf+", "vtf"),
)  # fmt: skip


def load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None  # type: ignore[no-any-return]


def main_row(c: Mapping[str, Any]) -> str:
    paper = PAPER_SR.get((c["field"], c["method"]))
    return (
        f"| {c['field']} | {c['method']} | {c['runs']} | {fmt(c['sr'], pct=True)} "
        f"({c['successes']}/{c['trackouts']}) | {ci_text(c.get('sr_ci95'))} | "
        f"{fmt(paper, pct=True)} | {fmt(c['cys_mean'])} | {fmt(c['cys_median'])} | "
        f"{fmt(c['rdo_mean'], 3)} | {fmt(c['rdo_median'], 3)} | "
        f"{fmt(c['rdo_left_out_share'], pct=True)} | {fmt(c['greedy_share'], pct=True)} | "
        f"{c['cut']} | {c['timeouts']} | {c['collisions']} |"
    )


def paired_rows(
    paired: Sequence[Mapping[str, Any]], keep: Sequence[tuple[str, str]] | None, tag: bool = False
) -> list[str]:
    head = (
        "| "
        + ("value | " if tag else "")
        + ("field | A − B | seeds | Δsr (pt) | 95 % CI (pt) | P(Δsr ≤ 0) | Δcys | Δcys 95 % CI |")
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    want = None if keep is None else {f"{a}|{b}": i for i, (a, b) in enumerate(keep)}
    rows = [p for p in paired if want is None or f"{p['a']}|{p['b']}" in want]
    if want is not None:
        rows.sort(
            key=lambda p: (
                _field_rank(p["field"]),
                _value_rank(p.get("value")),
                want[f"{p['a']}|{p['b']}"],
            )
        )
    for p in rows:
        sr, cys = p["sr"], p["cys"]
        pre = f"| {p.get('value')} " if tag else ""
        lines.append(
            f"{pre}| {p['field']} | {p['a']} − {p['b']} | {p['seeds']} | {points(sr['diff'])} | "
            f"{ci_text((sr['ci95_lo'], sr['ci95_hi']), style='points')} | {fmt(sr['p_le_0'])} | "
            f"{fmt(cys['diff'])} | {ci_text((cys['ci95_lo'], cys['ci95_hi']), pct=False, style='span')} |"
        )
    return lines


def _value_rank(value: object) -> tuple[int, float, str]:
    """Swept values in their natural order: numbers by size (not as text: 6 before 12)."""
    if isinstance(value, int | float):
        return (0, float(value), "")
    return (1, 0.0, str(value))


def _field_rank(field: str) -> int:
    return ("M", "S", "N").index(field) if field in ("M", "S", "N") else 3


def rdo_table(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    methods = [m for m in METHOD_LABEL if any(c["method"] == m for c in cells)]
    by = {(c["field"], c["method"]): c for c in cells}
    lines = [
        "| | " + " | ".join(METHOD_LABEL[m] for m in methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for f in ("M", "S", "N"):
        row = [f"{f} group"]
        for m in methods:
            c = by.get((f, m))
            paper = PAPER_RDO.get((f, m))
            row.append(
                (fmt(c["rdo_mean"], 3) if c else "–")
                + (f" ({paper:.3f})" if paper is not None else "")
            )
        lines.append("| " + " | ".join(row) + " |")
    return lines


def cys_table(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = [
        "| method | cys mean over all fields (ours) | runs with a success | paper |",
        "|---|---|---|---|",
    ]
    for m in METHOD_LABEL:
        vals = [v for c in cells if c["method"] == m for v in c["cys_per_run"] if v is not None]
        if not vals:
            continue
        paper = PAPER_CYS_MEAN_ALL_FIELDS.get(m)
        lines.append(f"| {m} | {sum(vals) / len(vals):.2f} | {len(vals)} | {fmt(paper)} |")
    return lines


def findings_table(summary: Mapping[str, Any]) -> list[str]:
    lines = [
        "| finding (design §5) | paper | deciding differences, 95 % CI over seeds | verdict |",
        "|---|---|---|---|",
    ]
    for f in findings(summary):
        ev = "; ".join(f"{c.text()} ({c.state})" for c in f.comparisons)
        lines.append(f"| {f.claim} | {f.paper} | {ev} | **{f.verdict}** |")
    return lines


def verdict_summary(summary: Mapping[str, Any]) -> list[str]:
    """The headline: sr per field and method (fields as rows) and each finding's verdict."""
    cells = summary["cells"]
    methods = [m for m in METHOD_LABEL if any(c["method"] == m for c in cells)]
    by = {(c["field"], c["method"]): c for c in cells}
    lines = [
        "sr per field and method (successes/Track-Outs), "
        f"{summary['config'].get('runs')} runs per cell:",
        "",
        "| field | " + " | ".join(METHOD_LABEL[m] for m in methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for f in ("M", "S", "N"):
        row = [f]
        for m in methods:
            c = by.get((f, m))
            row.append(
                "–"
                if c is None
                else f"{fmt(c['sr'], pct=True)} ({c['successes']}/{c['trackouts']})"
            )
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "The paper's findings (details in section 3):", ""]
    lines += [f"- {f.claim}: **{f.verdict}**" for f in findings(summary)]
    return lines


def _share(x: object) -> str:
    return fmt(x, pct=True)


def mechanism_table(study: Mapping[str, Any], param: bool = False) -> list[str]:
    head = (
        "| "
        + ("value | " if param else "")
        + (
            "field | method | Track-Outs | VTs stored per run | nearby VTs mean / max | ≥1 / ≥4 / ≥8 nearby | greedy "
            "branch: n, sr | random branch: n, sr | sr (n) by abs(bias) 13 / 39 / 64 / 90 deg | "
            "travelled (m) | source dist. at start (m) | gain to source (m) | ends farther | off upwind at LDP (median deg) | "
            "sign flips |"
        )
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for m in study["mechanism"]:
        br = m["sr_by_branch"]

        def branch(name: str, br: Mapping[str, Any] = br) -> str:
            b = br.get(name)
            return "–" if b is None else f"{b['n']}, {_share(b['sr'])}"

        bias = m.get("sr_by_abs_bias_deg")
        bias_text = (
            "–"
            if not bias
            else " / ".join(
                f"{_share(bias[k]['sr'])} ({bias[k]['n']})" if k in bias else "–"
                for k in ("13", "39", "64", "90")
            )
        )
        pre = f"| {m.get('value')} " if param else ""
        near = "–" if m["nearby_mean"] is None else f"{m['nearby_mean']:.2f} / {m['nearby_max']}"
        lines.append(
            f"{pre}| {m['field']} | {m['method']} | {m['trackouts']} | "
            f"{fmt(m.get('stored_per_run'), 1)} | {near} | "
            f"{_share(m['nearby_ge1_share'])} / {_share(m['nearby_ge4_share'])} / "
            f"{_share(m['nearby_ge8_share'])} | {branch('greedy')} | {branch('random')} | "
            f"{bias_text} | {fmt(m['travelled_mean_m'])} | {fmt(m.get('start_dist_mean_m'))} | "
            f"{fmt(m.get('source_gain_mean_m'))} | "
            f"{_share(m.get('away_share'))} | {fmt(m.get('off_upwind_l_median_deg'), 0)} | "
            f"{fmt(m['sign_flips_mean'])} |"
        )
    return lines


def sweep_table(summary: Mapping[str, Any]) -> list[str]:
    lines = [
        "| value | field | method | runs | sr (succ/total) | sr 95 % CI | cys mean | "
        "rdo mean | greedy share | timeouts |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {c['value']} | {c['field']} | {c['method']} | {c['runs']} | "
        f"{fmt(c['sr'], pct=True)} ({c['successes']}/{c['trackouts']}) | "
        f"{ci_text(c.get('sr_ci95'))} | {fmt(c['cys_mean'])} | {fmt(c['rdo_mean'], 3)} | "
        f"{_share(c['greedy_share'])} | {c['timeouts']} |"
        for c in summary["cells"]
    ]
    return lines


def vs_reference_rows(study: Mapping[str, Any]) -> list[str]:
    rows = study.get("vs_reference", [])
    if not rows:
        return []
    lines = [
        "| field | method | value − reference | seeds | Δsr (pt) | 95 % CI (pt) | Δcys |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in rows:
        sr = p["sr"]
        lines.append(
            f"| {p['field']} | {p['a']} | {p['value']} − {p['reference']} | {p['seeds']} | "
            f"{points(sr['diff'])} | {ci_text((sr['ci95_lo'], sr['ci95_hi']), style='points')} | "
            f"{fmt(p['cys']['diff'])} |"
        )
    return lines


def _command(part: Part, runs: int, workers: int) -> list[str]:
    return [
        f"Command (seed base {part.seed}, run i uses seed {part.seed} + i): "
        f"`{part.command(runs, workers)}`; the whole study: "
        f"`cpt study --out docs/results --only {part.name}`.",
        "",
    ]


def render(out: Path, plan: Sequence[Part], workers: int = 2) -> dict[str, list[str]]:
    """Named Markdown blocks for every part whose summary.json exists under ``out``."""
    blocks: dict[str, list[str]] = {}
    for part in plan:
        summary = load(out / part.name / "summary.json")
        study = load(out / part.name / "study.json")
        if summary is None:
            continue
        n = int(summary["config"]["runs"])
        cmd = _command(part, n, workers)
        if part.param is None and part.name != "main":
            blocks[f"part_{part.name}"] = [
                *cmd,
                f"*{part.question}*",
                "",
                MAIN_HEAD,
                "|" + "---|" * (MAIN_HEAD.count("|") - 1),
                *(main_row(c) for c in summary["cells"]),
                "",
                "Paired differences on common seeds:",
                "",
                *paired_rows(summary["paired"], KEY_PAIRS),
                "",
                "The paper's findings judged on this campaign:",
                "",
                *findings_table(summary),
            ]
            continue
        if part.param is None:
            cells = summary["cells"]
            blocks["main"] = [
                *cmd,
                MAIN_HEAD,
                "|" + "---|" * (MAIN_HEAD.count("|") - 1),
                *(main_row(c) for c in cells),
            ]
            blocks["main_paired"] = paired_rows(summary["paired"], KEY_PAIRS)
            blocks["main_rdo"] = rdo_table(cells)
            blocks["main_cys"] = cys_table(cells)
            blocks["findings"] = findings_table(summary)
            blocks["verdict_summary"] = verdict_summary(summary)
            if study is not None:
                blocks["main_mechanism"] = mechanism_table(study)
                blocks["paper_counts"], blocks["paper_gate"] = arithmetic.tables(study, n)
            continue
        lines = [
            *cmd,
            f"*{part.question}* (`{part.param}`, reference {part.reference})",
            "",
            *sweep_table(summary),
            "",
        ]
        if study is not None and study.get("vs_reference"):
            lines += [
                "Each value against the reference value, same method, same seeds:",
                "",
                *vs_reference_rows(study),
                "",
            ]
        if study is not None and study.get("vs_controls"):
            lines += [
                "Each cell against the main campaign's controls on the same seeds (the "
                "controls do not read this setting):",
                "",
                *paired_rows(study["vs_controls"], None, tag=True),
                "",
            ]
        if summary["paired"]:
            lines += [
                "Methods against each other at each value, same seeds:",
                "",
                *paired_rows(summary["paired"], KEY_PAIRS, tag=True),
                "",
            ]
        if study is not None:
            lines += ["Mechanism:", "", *mechanism_table(study, param=True), ""]
        lines.append(f"![{part.name}](results/{part.name}/figures/lines.png)")
        blocks[f"part_{part.name}"] = lines
    blocks.update(learning_blocks(out))
    # these modules import this one
    from services.experiments.study.airs import blocks as air_blocks
    from services.experiments.study.calibrated import blocks as calibration_blocks

    blocks.update(air_blocks(out))
    blocks.update(calibration_blocks(out, MAIN_HEAD, main_row))
    return blocks


def learning_blocks(out: Path) -> dict[str, list[str]]:
    """Fleet memory and the held-out verdict (design §6), from their campaigns' summaries."""
    from services.experiments.study.learning import (
        by_index_table,
        curves_table,
        verdict_table,
    )

    blocks: dict[str, list[str]] = {}
    for name in SEQUENCE_PARTS:
        summary = load(out / name / "summary.json")
        if summary is None:
            continue
        cfg = summary["config"]
        cmd = (
            f"Command: `cpt campaign --fields {','.join(cfg['fields'])} --methods "
            f"{','.join(cfg['methods'])} --runs {cfg['runs']} --sequence {cfg['sequence']} "
            f"--seed {cfg['seed']} --transport {cfg['transport']} --workers {cfg['workers']}"
            f"{_sets_text(cfg['overrides'])} --name {cfg['name']} --resume "
            f"--out docs/results/{name}`."
        )
        blocks[f"{name}_curves"] = [cmd, "", *curves_table(summary)]
        blocks[f"{name}_by_index"] = by_index_table(summary)
        if name in HELDOUT_FAMILIES:
            blocks[f"{name}_verdict"] = verdict_table(summary)
    return blocks


# The fleet-memory campaigns (``cpt campaign --sequence``, not parts of the plan: the held-out
# ones run once, by hand, with the code frozen), and those judged by the held-out family.
SEQUENCE_PARTS = ("heldout", "heldout_cfd", "fleet_dev")
HELDOUT_FAMILIES = ("heldout", "heldout_cfd")


def _sets_text(overrides: Mapping[str, Mapping[str, object]]) -> str:
    """A campaign's overrides as the ``--set`` options that give them (summary.json's config)."""
    return "".join(
        f" --set {k}={v}"
        for group in ("request", "params", "world")
        for k, v in overrides.get(group, {}).items()
    )


def learning_figures(out: Path) -> None:
    """The learning curves of the fleet-memory campaigns (drawn beside the tables, not in them)."""
    from services.experiments.study.learning import curve_figure

    for name in SEQUENCE_PARTS:
        summary = load(out / name / "summary.json")
        if summary is not None:
            curve_figure(summary, out / name / "figures" / "learning_curve.png")


_BLOCK = re.compile(
    r"(<!-- study:(?P<name>[a-z_0-9]+) -->\n)(?P<body>.*?)(<!-- /study:(?P=name) -->)", re.DOTALL
)


def fill(text: str, blocks: Mapping[str, Sequence[str]]) -> str:
    """Replace the body of every ``<!-- study:NAME -->`` block whose NAME is in ``blocks``."""

    def repl(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in blocks:
            return m.group(0)
        return m.group(1) + "\n".join(blocks[name]) + "\n" + m.group(4)

    return _BLOCK.sub(repl, text)


# A number quoted in a sentence: ``<!-- n:NAME -->48.4 %<!-- /n -->`` (services/experiments/
# study/quotes.py names them); the text between the markers is what the reader sees.
_QUOTE = re.compile(r"(?<!`)<!-- n:(?P<name>[^ <>`]+) -->(?P<text>[^<`\n]*)<!-- /n -->")


def fill_quotes(text: str, quotes: Mapping[str, str]) -> str:
    """Replace the text of every inline ``<!-- n:NAME -->`` quote whose NAME is in ``quotes``."""

    def repl(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in quotes:
            return m.group(0)
        return f"<!-- n:{name} -->{quotes[name]}<!-- /n -->"

    return _QUOTE.sub(repl, text)


def quote_names(text: str) -> list[str]:
    """The NAME of every inline quote of a report, in order."""
    return [m.group("name") for m in _QUOTE.finditer(text)]


def rendered(
    text: str, blocks: Mapping[str, Sequence[str]], quotes: Mapping[str, str] | None = None
) -> str:
    """The report as the study files make it: its blocks and its inline quotes filled."""
    return fill_quotes(fill(text, blocks), quotes or {})


def block(text: str, name: str) -> str | None:
    """The body of one generated block of a report, or None."""
    for m in _BLOCK.finditer(text):
        if m.group("name") == name:
            return m.group("body")
    return None


def write(
    out: Path,
    blocks: Mapping[str, Sequence[str]],
    report: Path | None,
    quotes: Mapping[str, str] | None = None,
) -> list[str]:
    """tables.md and the report's blocks and quotes; the report's quote names with no value."""
    lines = ["# Study tables (generated by `cpt study`; do not edit)", ""]
    for name, body in blocks.items():
        lines += [f"## {name}", "", *body, ""]
    # images are linked from the report (docs/results.md), relative to it
    (out / "tables.md").write_text("\n".join(x for x in lines if not x.startswith("![")))
    if report is None or not report.exists():
        return []
    text = report.read_text()
    report.write_text(rendered(text, blocks, quotes))
    return [n for n in quote_names(text) if n not in (quotes or {})]
