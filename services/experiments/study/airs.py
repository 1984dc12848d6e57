"""The study in two airs: the kinematic campaigns and their CFD twins, side by side.

Each table reads two summary files (and study.json where the mechanism is compared) of parts that
ran the same cells on the same seeds, one in the kinematic air (docs/world_sim.md) and one with
``airflow = cfd`` ("Computed airflow"), so a reader sees which verdict, difference or mechanism
figure the air changes. Nothing is computed here that the parts' own files do not give: verdicts
are ``findings.findings`` and ``learning.family`` of each summary, intervals the paired bootstrap
each campaign already ran.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from services.experiments.findings import findings
from services.experiments.study.learning import family
from services.experiments.text import fmt, points

# (kinematic part, CFD part): the main campaign and the held-out learner family
MAIN_PAIR = ("main", "main_cfd")
HELDOUT_PAIR = ("heldout", "heldout_cfd")
FIELDS = ("M", "S", "N")
# The pairs that carry the report's claims (section 3) and the S argument of section 5.
CLAIM_PAIRS = (
    ("cvtf", "bus"), ("cvtf", "rbus"), ("rbus", "bus"), ("bus", "stay"), ("rbus", "stay"),
    ("cvtf", "stay"), ("cvtf+", "cvtf"),
)  # fmt: skip
MECHANISM_METHODS = ("bus", "rbus", "cvtf", "stay")


def load(path: Path) -> dict[str, Any] | None:
    """A summary or study file, None if the part has not run (tables.load: that module
    renders these blocks and so cannot be imported from here)."""
    return json.loads(path.read_text()) if path.exists() else None  # type: ignore[no-any-return]


def _ab(a: str, b: str) -> str:
    return f"{a} / {b}"


def findings_beside(
    columns: Sequence[tuple[str, Mapping[str, Any]]],
) -> list[str]:
    """Each finding of design §5 with its verdict in every (label, summary) column."""
    judged = [(label, {f.claim: f for f in findings(s)}) for label, s in columns]
    claims = [f.claim for f in findings(columns[0][1])]
    lines = [
        "| finding (design §5) | paper | " + " | ".join(label for label, _ in judged) + " |",
        "|---|---|" + "---|" * len(judged),
    ]
    for claim in claims:
        paper = judged[0][1][claim].paper
        verdicts = [f"**{by[claim].verdict}**" if claim in by else "–" for _, by in judged]
        lines.append(f"| {claim} | {paper} | " + " | ".join(verdicts) + " |")
    return lines


def _pair_text(p: Mapping[str, Any] | None) -> str:
    if p is None:
        return "–"
    sr = p["sr"]
    return f"{points(sr['diff'])} [{points(sr['ci95_lo'])}, {points(sr['ci95_hi'])}]"


def paired_beside(
    kin: Mapping[str, Any], cfd: Mapping[str, Any], pairs: Sequence[tuple[str, str]] = CLAIM_PAIRS
) -> list[str]:
    """Paired sr differences (pt, 95 % CI over seeds) of the same pairs in both airs."""
    by = [{(p["field"], p["a"], p["b"]): p for p in s["paired"]} for s in (kin, cfd)]
    lines = [
        "| field | A − B | kinematic Δsr (pt) [95 % CI] | CFD Δsr (pt) [95 % CI] |",
        "|---|---|---|---|",
    ]
    for f in FIELDS:
        for a, b in pairs:
            k, c = (d.get((f, a, b)) for d in by)
            if k is None and c is None:
                continue
            lines.append(f"| {f} | {a} − {b} | {_pair_text(k)} | {_pair_text(c)} |")
    return lines


def sr_beside(kin: Mapping[str, Any], cfd: Mapping[str, Any]) -> list[str]:
    """Pooled sr (successes/Track-Outs) and Track-Outs per run of every cell in both airs."""
    by = [{(c["field"], c["method"]): c for c in s["cells"]} for s in (kin, cfd)]
    lines = [
        "| field | method | kinematic sr (succ/total) | CFD sr (succ/total) "
        "| Track-Outs per run kinematic / CFD | cys mean kinematic / CFD |",
        "|---|---|---|---|---|---|",
    ]
    for f in FIELDS:
        for key in [k for k in by[0] if k[0] == f]:
            k, c = by[0][key], by[1].get(key)
            if c is None:
                continue
            lines.append(
                f"| {f} | {key[1]} | {fmt(k['sr'], pct=True)} ({k['successes']}/{k['trackouts']}) "
                f"| {fmt(c['sr'], pct=True)} ({c['successes']}/{c['trackouts']}) | "
                f"{_ab(fmt(k['trackouts'] / k['runs'], 1), fmt(c['trackouts'] / c['runs'], 1))} | "
                f"{_ab(fmt(k['cys_mean']), fmt(c['cys_mean']))} |"
            )
    return lines


def mechanism_beside(
    kin: Mapping[str, Any], cfd: Mapping[str, Any], methods: Sequence[str] = MECHANISM_METHODS
) -> list[str]:
    """Section 5's measures per cell, kinematic / CFD (study.json's ``mechanism``)."""
    by = [{(m["field"], m["method"]): m for m in s["mechanism"]} for s in (kin, cfd)]
    cols = (
        ("off upwind at LDP (median deg)", "off_upwind_l_median_deg", 0, False),
        ("ends farther", "away_share", 1, True),
        ("travelled (m)", "travelled_mean_m", 2, False),
        ("gain to source (m)", "source_gain_mean_m", 2, False),
        ("source dist. at start (m)", "start_dist_mean_m", 2, False),
        ("sign flips", "sign_flips_mean", 2, False),
    )
    lines = [
        "| field | method | " + " | ".join(c[0] for c in cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for f in FIELDS:
        for m in methods:
            k, c = by[0].get((f, m)), by[1].get((f, m))
            if k is None or c is None:
                continue
            cells = [
                _ab(fmt(k.get(key), d, pct=pct), fmt(c.get(key), d, pct=pct))
                for _, key, d, pct in cols
            ]
            lines.append(f"| {f} | {m} | " + " | ".join(cells) + " |")
    return lines


def heldout_beside(kin: Mapping[str, Any], cfd: Mapping[str, Any]) -> list[str]:
    """The held-out family (``learning.family``) in both airs, each with its own Holm correction."""
    rows = [{(r["field"], r["comparison"]): r for r in family(s)} for s in (kin, cfd)]
    lines = [
        "| field | comparison (A − B, pooled sr) | kinematic Δ (pt), p Holm | verdict "
        "| CFD Δ (pt), p Holm | verdict |",
        "|---|---|---|---|---|---|",
    ]

    def text(r: Mapping[str, Any] | None) -> tuple[str, str]:
        if r is None:
            return "–", "–"
        return (
            f"{points(r['diff'])}, {r['p_holm']:.4f}",
            "**holds**" if r["holds"] else "does not hold",
        )

    for key in rows[0]:
        (kd, kv), (cd, cv) = text(rows[0][key]), text(rows[1].get(key))
        lines.append(f"| {key[0]} | {key[1]} | {kd} | {kv} | {cd} | {cv} |")
    return lines


def blocks(out: Path) -> dict[str, list[str]]:
    """The side-by-side blocks whose two parts' files exist under ``out``."""
    got: dict[str, list[str]] = {}
    kin, cfd = (load(out / n / "summary.json") for n in MAIN_PAIR)
    if kin is not None and cfd is not None:
        got["cfd_findings"] = findings_beside([("kinematic air", kin), ("CFD air", cfd)])
        got["cfd_paired"] = paired_beside(kin, cfd)
        got["cfd_sr"] = sr_beside(kin, cfd)
        ks, cs = (load(out / n / "study.json") for n in MAIN_PAIR)
        if ks is not None and cs is not None:
            got["cfd_mechanism"] = mechanism_beside(ks, cs)
    hk, hc = (load(out / n / "summary.json") for n in HELDOUT_PAIR)
    if hk is not None and hc is not None:
        got["cfd_heldout"] = heldout_beside(hk, hc)
    return got
