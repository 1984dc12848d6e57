"""Learning that pays (design §6): the held-out verdict and the fleet-memory tables and figure.

Everything here is computed from committed summary files alone (``summary.json`` of a campaign
run with ``--sequence K``, whose cells keep ``sr_by_index`` and ``sequence_counts``), so
``cpt study --render-only`` redraws the tables and the test of docs/results.md checks them.

The held-out family (design §6.4) was fixed before the held-out campaign ran: per field, the
shared learner cvtf-ctx against BUS, rBUS and stay (it beats the baselines), against its frozen
form (the gain comes from learning), against its private form vtf-ctx (sharing pays), and its
rise along the sequence against the frozen form's rise (the curve rises because it learns).
Every comparison is one-sided ("A > B"), paired over the sequences both ran (same seeds), with
the bootstrap of services/experiments/sequences.py, and the family's p-values are adjusted by
Holm's step-down method; a comparison holds when its adjusted p is at most 0.05.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from services.experiments.sequences import (
    Table,
    halves,
    holm,
    paired_over_sequences,
    positions_of,
    rise,
    table_from_rows,
)

LEARNER = "cvtf-ctx"
PRIVATE = "vtf-ctx"
FROZEN = "cvtf-ctx-frozen"
BASELINES = ("bus", "rbus", "stay")
FIELDS = ("M", "S", "N")
ALPHA = 0.05
ORDER = (
    "bus",
    "rbus",
    "stay",
    "vtf",
    "cvtf",
    "vtf-frozen",
    "cvtf-frozen",
    "vtf-ctx",
    "cvtf-ctx",
    "vtf-ctx-frozen",
    "cvtf-ctx-frozen",
)
COLOUR = {
    "bus": "#4c72b0",
    "rbus": "#55a868",
    "stay": "#8c8c8c",
    "vtf": "#dd8452",
    "cvtf": "#c44e52",
    "vtf-ctx": "#f0b27a",
    "cvtf-ctx": "#8172b3",
    "cvtf-ctx-frozen": "#000000",
    "vtf-frozen": "#937860",
    "cvtf-frozen": "#da8bc3",
    "vtf-ctx-frozen": "#64b5cd",
}


def _tables(summary: Mapping[str, Any]) -> dict[tuple[str, str], Table]:
    return {
        (c["field"], c["method"]): table_from_rows(c["sequence_counts"])
        for c in summary["cells"]
        if "sequence_counts" in c and "param" not in c
    }


def family(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The held-out family's comparisons, with Holm-adjusted p-values and verdicts."""
    seed = int(summary["config"]["seed"])
    t = _tables(summary)
    rows: list[dict[str, Any]] = []
    for n, f in enumerate(FIELDS):
        if (f, LEARNER) not in t:
            continue
        salt = 1000 + 16 * n
        for j, b in enumerate((*BASELINES, FROZEN, PRIVATE)):
            if (f, b) in t:
                res = paired_over_sequences(t[(f, LEARNER)], t[(f, b)], seed=seed, salt=salt + j)
                rows.append({"field": f, "comparison": f"{LEARNER} − {b}", "b": b, **res})
        if (f, FROZEN) in t:
            res = rise(t[(f, LEARNER)], t[(f, FROZEN)], seed=seed, salt=salt + 8)
            what = f"rise of {LEARNER} − rise of {FROZEN}"
            rows.append({"field": f, "comparison": what, "b": FROZEN, **res})
    ps = [r["p_le_0"] if r["p_le_0"] is not None else 1.0 for r in rows]
    for r, adj in zip(rows, holm(ps), strict=True):
        r["p_holm"] = adj
        r["holds"] = adj <= ALPHA and r["diff"] is not None and r["diff"] > 0
    return rows


def curve_rows(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per cell: sr over all positions, early and late halves, the rise with its interval."""
    seed = int(summary["config"]["seed"])
    t = _tables(summary)
    out = []
    for n, c in enumerate(summary["cells"]):
        key = (c["field"], c["method"])
        if key not in t:
            continue
        table = t[key]
        early, late = halves(positions_of(table))
        e = [p for p in c["sr_by_index"] if p["index"] in early]
        la = [p for p in c["sr_by_index"] if p["index"] in late]
        out.append(
            {
                "field": c["field"],
                "method": c["method"],
                "sr": c["sr"],
                "successes": c["successes"],
                "trackouts": c["trackouts"],
                "early": _pooled(e),
                "late": _pooled(la),
                "rise": rise(table, seed=seed, salt=2000 + n),
                "greedy_share": c.get("greedy_share"),
                "sequences": len(table),
            }
        )
    return out


def _pooled(points: Sequence[Mapping[str, Any]]) -> float | None:
    total = sum(p["trackouts"] for p in points)
    return sum(p["successes"] for p in points) / total if total else None


def _pct(x: float | None, digits: int = 1) -> str:
    return "–" if x is None else f"{100.0 * x:.{digits}f} %"


def _pt(x: float | None) -> str:
    return "–" if x is None else f"{100.0 * x:+.1f}"


def _ci(r: Mapping[str, Any]) -> str:
    if r.get("ci95_lo") is None:
        return "–"
    return f"{100.0 * r['ci95_lo']:+.1f} … {100.0 * r['ci95_hi']:+.1f}"


def _rank(method: str) -> int:
    return ORDER.index(method) if method in ORDER else len(ORDER)


def curves_table(summary: Mapping[str, Any]) -> list[str]:
    rows = sorted(curve_rows(summary), key=lambda r: (FIELDS.index(r["field"]), _rank(r["method"])))
    head = (
        "| field | method | sequences | sr (succ/total) | sr runs 0–4 | sr runs 5–9 "
        "| rise (pt) | rise 95 % CI (pt) | greedy share |"
    )
    return [head, "|" + "---|" * 9] + [
        f"| {r['field']} | {r['method']} | {r['sequences']} | {_pct(r['sr'])} "
        f"({r['successes']}/{r['trackouts']}) | {_pct(r['early'])} | {_pct(r['late'])} | "
        f"{_pt(r['rise']['diff'])} | {_ci(r['rise'])} | {_pct(r['greedy_share'])} |"
        for r in rows
    ]


def by_index_table(summary: Mapping[str, Any]) -> list[str]:
    cells = [c for c in summary["cells"] if "sr_by_index" in c and "param" not in c]
    cells.sort(key=lambda c: (FIELDS.index(c["field"]), _rank(c["method"])))
    if not cells:
        return []
    idx = [p["index"] for p in cells[0]["sr_by_index"]]
    lines = [
        "| field | method | " + " | ".join(f"run {i}" for i in idx) + " |",
        "|" + "---|" * (2 + len(idx)),
    ]
    for c in cells:
        vals = {p["index"]: p["sr"] for p in c["sr_by_index"]}
        lines.append(
            f"| {c['field']} | {c['method']} | "
            + " | ".join(_pct(vals.get(i), 0) for i in idx)
            + " |"
        )
    return lines


def verdict_table(summary: Mapping[str, Any]) -> list[str]:
    lines = [
        "| field | comparison (A − B, pooled sr) | sequences | Δ (pt) | 95 % CI (pt) "
        "| p (one-sided) | p Holm | verdict |",
        "|" + "---|" * 8,
    ]
    for r in family(summary):
        p = "–" if r["p_le_0"] is None else f"{r['p_le_0']:.4f}"
        verdict = "**holds**" if r["holds"] else "does not hold"
        lines.append(
            f"| {r['field']} | {r['comparison']} | {r['sequences']} | {_pt(r['diff'])} | "
            f"{_ci(r)} | {p} | {r['p_holm']:.4f} | {verdict} |"
        )
    return lines


def curve_figure(summary: Mapping[str, Any], path: Path, title: str = "") -> Path:
    """sr at each position of the sequence, one panel per field, 95 % bands over sequences."""
    cells = [c for c in summary["cells"] if "sr_by_index" in c and "param" not in c]
    fields = [f for f in FIELDS if any(c["field"] == f for c in cells)]
    fig, axes = plt.subplots(
        1, max(1, len(fields)), figsize=(4.2 * max(1, len(fields)), 3.6), squeeze=False
    )
    for ax, f in zip(axes[0], fields, strict=False):
        for c in sorted((c for c in cells if c["field"] == f), key=lambda c: _rank(c["method"])):
            pts = [p for p in c["sr_by_index"] if p["sr"] is not None]
            xs = [p["index"] for p in pts]
            colour = COLOUR.get(c["method"], "#333333")
            ax.plot(
                xs,
                [p["sr"] for p in pts],
                marker="o",
                ms=3,
                color=colour,
                label=c["method"],
                lw=2.0 if c["method"] == LEARNER else 1.0,
            )
            band = [p for p in pts if p["sr_ci95"] is not None]
            if c["method"] in (LEARNER, FROZEN) and band:
                ax.fill_between(
                    [p["index"] for p in band],
                    [p["sr_ci95"][0] for p in band],
                    [p["sr_ci95"][1] for p in band],
                    color=colour,
                    alpha=0.15,
                )
        ax.set_title(f"field {f}")
        ax.set_xlabel("run in the sequence")
        ax.set_ylabel("pooled sr")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, frameon=False)
    if title:
        fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
