"""The numbers docs/results.md's prose quotes, by name, from the committed study files alone.

A sentence of the report quotes a measured number as an inline block
``<!-- n:NAME -->48.4 %<!-- /n -->``; ``cpt study`` (also with ``--render-only``) rewrites the text
between the markers from ``quotes(out, plan)``, as it rewrites the tables' blocks, so a number
edited by hand, or left stale by a rerun, shows as a difference (the test of the report and
``.ci/run`` fail on it). Names are paths, built the same way for every part:

- ``PART/FIELD/METHOD[@VALUE]/STAT``, a cell of ``PART/summary.json`` (``@VALUE`` in a sweep):
  ``sr`` ``sr0`` (pooled sr, 1 or 0 decimals), ``counts`` (successes/Track-Outs), ``greedy``
  ``greedy0`` (greedy share), ``tpr`` ``tpr0`` (Track-Outs per run), ``cys``; and from
  ``study.json``: ``stored`` ``stored0`` (VTs stored per run), ``nearby`` (mean nearby VTs),
  ``ge1`` ``ge4`` ``ge8`` (share with at least 1, 4, 8 nearby), ``flips`` (sign flips), ``start``
  (source distance at the start, m), ``offup`` (median deg off upwind at the LDP), ``away``
  (share ending farther from the source), ``travelled`` and ``gain`` (m), ``biasB`` (sr of the Track-Outs given |bias| B deg),
  ``vsref/diff|lo|hi`` (against the reference value);
- ``PART/FIELD/A-B[@VALUE]/diff|lo|hi``: a paired difference (summary.json's ``paired`` and
  study.json's ``vs_controls``), signed percentage points; ``PART/WHERE/A-B/cys|rdo/diff|lo|hi``
  a finding's difference of means (WHERE a field or ``all``);
- ``PART/runs``, ``PART/seed``, ``PART/seed_last`` (and ``PART/sequence``, ``PART/sequences``
  with fleet memory): the part's configuration;
- ``heldout/FIELD/vs/B/diff|lo|hi|p|holm``: the held-out family (``learning.family``; B a
  baseline, the frozen or private form, or ``rise``); ``heldout/FIELD/METHOD/rise|rise_lo|
  rise_hi|rise_p|early|late`` (``learning.curve_rows``), ``.../runI`` and ``.../run1+min|max``
  (sr at a position of the sequence, 0 decimals);
- ``paper/FIELD/...``: section 5.1's arithmetic (``arithmetic.quotes``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import services.experiments.study.arithmetic as arithmetic
import services.experiments.study.learning as learning
from services.experiments.findings import findings
from services.experiments.study.parts import Part
from services.experiments.study.tables import load
from services.experiments.text import MISSING, points

# campaigns outside the plan whose summaries the prose quotes (run by hand, once: held out)
LEARNING_PARTS = ("heldout", "heldout_paper", "heldout_cfd", "heldout_calibrated")


def _pct(x: float | None, digits: int = 1) -> str:
    return MISSING if x is None else f"{100.0 * x:.{digits}f} %"


def _num(x: float | None, digits: int) -> str:
    return MISSING if x is None else f"{x:.{digits}f}"


def _value(v: object) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)


def _cell_key(part: str, c: Mapping[str, Any]) -> str:
    at = f"@{_value(c['value'])}" if "value" in c else ""
    return f"{part}/{c['field']}/{c['method']}{at}"


def _pair_key(part: str, p: Mapping[str, Any]) -> str:
    at = f"@{_value(p['value'])}" if p.get("value") is not None else ""
    return f"{part}/{p['field']}/{p['a']}-{p['b']}{at}"


def _interval(out: dict[str, str], key: str, r: Mapping[str, Any]) -> None:
    out[f"{key}/diff"] = points(r["diff"])
    out[f"{key}/lo"] = points(r["ci95_lo"])
    out[f"{key}/hi"] = points(r["ci95_hi"])


def summary_quotes(part: str, summary: Mapping[str, Any]) -> dict[str, str]:
    cfg = summary["config"]
    out = {
        f"{part}/runs": str(cfg["runs"]),
        f"{part}/seed": str(cfg["seed"]),
        f"{part}/seed_last": str(int(cfg["seed"]) + int(cfg["runs"]) - 1),
    }
    if cfg.get("sequence"):  # fleet memory: runs in sequences of K (design §6.2)
        out[f"{part}/sequence"] = str(cfg["sequence"])
        out[f"{part}/sequences"] = str(int(cfg["runs"]) // int(cfg["sequence"]))
    for c in summary["cells"]:
        key = _cell_key(part, c)
        tpr = c["trackouts"] / c["runs"] if c["runs"] else None
        out |= {
            f"{key}/sr": _pct(c["sr"]),
            f"{key}/sr0": _pct(c["sr"], 0),
            f"{key}/counts": f"{c['successes']}/{c['trackouts']}",
            f"{key}/greedy": _pct(c.get("greedy_share")),
            f"{key}/greedy0": _pct(c.get("greedy_share"), 0),
            f"{key}/tpr": _num(tpr, 1),
            f"{key}/tpr0": _num(tpr, 0),
            f"{key}/cys": _num(c.get("cys_mean"), 2),
        }
    for p in summary.get("paired", []):
        _interval(out, _pair_key(part, p), p["sr"])
    if summary.get("paired"):
        out |= finding_quotes(part, summary)
    return out


_LABEL = re.compile(r"(?P<where>[^:]+): (?P<a>\S+) − (?P<b>\S+) (?P<metric>cys|rdo)")


def finding_quotes(part: str, summary: Mapping[str, Any]) -> dict[str, str]:
    """The findings' differences of means (cys, rdo; their sr differences are the paired ones):
    ``PART/WHERE/A-B/METRIC/diff|lo|hi``, WHERE a field or ``all`` (all fields pooled)."""
    out: dict[str, str] = {}
    for f in findings(summary):
        for c in f.comparisons:
            m = _LABEL.fullmatch(c.label)
            if m is None or c.pct:
                continue
            where = "all" if m["where"] == "all fields" else m["where"]
            key = f"{part}/{where}/{m['a']}-{m['b']}/{m['metric']}"
            out |= {
                f"{key}/diff": "–" if c.diff is None else f"{c.diff:+.2f}",
                f"{key}/lo": "–" if c.lo is None else f"{c.lo:+.2f}",
                f"{key}/hi": "–" if c.hi is None else f"{c.hi:+.2f}",
            }
    return out


def study_quotes(part: str, study: Mapping[str, Any]) -> dict[str, str]:
    out: dict[str, str] = {}
    for m in study.get("mechanism", []):
        key = _cell_key(part, m)
        out |= {
            f"{key}/stored": _num(m.get("stored_per_run"), 1),
            f"{key}/stored0": _num(m.get("stored_per_run"), 0),
            f"{key}/nearby": _num(m.get("nearby_mean"), 2),
            f"{key}/ge1": _pct(m.get("nearby_ge1_share")),
            f"{key}/ge4": _pct(m.get("nearby_ge4_share")),
            f"{key}/ge8": _pct(m.get("nearby_ge8_share")),
            f"{key}/flips": _num(m.get("sign_flips_mean"), 2),
            f"{key}/start": _num(m.get("start_dist_mean_m"), 2),
            f"{key}/offup": _num(m.get("off_upwind_l_median_deg"), 0),
            f"{key}/away": _pct(m.get("away_share")),
            f"{key}/travelled": _num(m.get("travelled_mean_m"), 2),
            f"{key}/gain": _num(m.get("source_gain_mean_m"), 2),
        }
        for b, entry in (m.get("sr_by_abs_bias_deg") or {}).items():
            out[f"{key}/bias{b}"] = _pct(entry["sr"])
    for r in study.get("vs_reference", []):
        _interval(out, _cell_key(part, {**r, "method": r["a"]}) + "/vsref", r["sr"])
    for p in study.get("vs_controls", []):
        _interval(out, _pair_key(part, p), p["sr"])
    return out


def learning_quotes(part: str, summary: Mapping[str, Any]) -> dict[str, str]:
    """The held-out family, the learning curves and sr by position of a ``--sequence`` campaign."""
    out: dict[str, str] = {}
    for r in learning.family(summary):
        b = "rise" if r["comparison"].startswith("rise") else r["b"]
        key = f"{part}/{r['field']}/vs/{b}"
        _interval(out, key, r)
        out[f"{key}/p"] = _num(r["p_le_0"], 2)
        out[f"{key}/holm"] = _num(r["p_holm"], 2)
    for r in learning.curve_rows(summary):
        key = f"{part}/{r['field']}/{r['method']}"
        rise = r["rise"]
        out |= {
            f"{key}/rise": points(rise["diff"]),
            f"{key}/rise_lo": points(rise["ci95_lo"]),
            f"{key}/rise_hi": points(rise["ci95_hi"]),
            f"{key}/rise_p": _num(rise["p_le_0"], 2),
            f"{key}/early": _pct(r["early"], 0),
            f"{key}/late": _pct(r["late"], 0),
        }
    for c in summary["cells"]:
        if "sr_by_index" not in c or "param" in c:
            continue
        key = _cell_key(part, c)
        later = [p["sr"] for p in c["sr_by_index"] if p["index"] >= 1 and p["sr"] is not None]
        for p in c["sr_by_index"]:
            out[f"{key}/run{p['index']}"] = _pct(p["sr"], 0)
        if later:
            out[f"{key}/run1+min"] = _pct(min(later), 0)
            out[f"{key}/run1+max"] = _pct(max(later), 0)
    return out


def quotes(out: Path, plan: Sequence[Part]) -> dict[str, str]:
    """Every quotable number of the study files under ``out``, by name (see the module doc)."""
    found: dict[str, str] = {}
    for name in [p.name for p in plan] + list(LEARNING_PARTS):
        summary = load(out / name / "summary.json")
        if summary is None:
            continue
        found |= summary_quotes(name, summary)
        study = load(out / name / "study.json")
        if study is not None:
            found |= study_quotes(name, study)
        if any("sequence_counts" in c for c in summary["cells"]):
            found |= learning_quotes(name, summary)
        if name == "main" and study is not None:
            found |= arithmetic.quotes(study, int(summary["config"]["runs"]))
    return found
