"""The paper's findings (design §5) judged from a campaign's summary.json alone: the one engine
behind ``cpt reproduce``'s report and the study's findings table.

Each finding is a set of comparisons; each comparison is a bootstrap difference over the seeds
(paired: run i of both cells shares its world). A comparison *holds* when its 95 % interval lies
above 0, is *reversed* when it lies below 0, is *identical* when both cells gave the same value on
every seed (the interval is [0, 0]: e.g. VTF and cVTF when neither ever takes the greedy branch),
and is *noise* otherwise. A finding holds when every comparison holds, does not hold when one is
reversed or identical, and otherwise cannot be told apart from noise.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from services.experiments.paired import paired_mean_difference, paired_ratio_difference
from services.experiments.report import PAPER_CYS_MEAN_ALL_FIELDS, PAPER_RDO, PAPER_SR
from services.experiments.text import ci_text
from services.tracker.bootstrap import bootstrap_rng

HOLDS = "holds"
NOT = "does not hold"
NOISE = "cannot be told apart from noise"


@dataclass(frozen=True)
class Comparison:
    label: str  # e.g. "S: VTF − BUS sr"
    diff: float | None
    lo: float | None
    hi: float | None
    pct: bool  # a difference of fractions (shown in points)

    @property
    def state(self) -> str:
        if self.diff is None or self.lo is None or self.hi is None:
            return "n/a"
        if self.lo == 0.0 and self.hi == 0.0 and self.diff == 0.0:
            return "identical"
        if self.lo > 0:
            return "holds"
        if self.hi < 0:
            return "reversed"
        return "noise"

    def text(self) -> str:
        if self.diff is None:
            return f"{self.label}: n/a"
        ci = ci_text((self.lo, self.hi), pct=self.pct, style="signed")
        if self.pct:
            return f"{self.label} {100 * self.diff:+.1f} pt {ci}"
        return f"{self.label} {self.diff:+.2f} {ci}"


@dataclass(frozen=True)
class Finding:
    claim: str
    paper: str
    comparisons: tuple[Comparison, ...]
    # "greater": every comparison should hold; "alike": every interval should contain 0
    sense: str = "greater"

    @property
    def verdict(self) -> str:
        states = [c.state for c in self.comparisons if c.state != "n/a"]
        if not states:
            return "not measured"
        if self.sense == "alike":
            return HOLDS if all(s in ("noise", "identical") for s in states) else NOT
        if all(s == "holds" for s in states):
            return HOLDS
        if any(s in ("reversed", "identical") for s in states):
            return NOT
        return NOISE


def _cell(cells: Sequence[Mapping[str, Any]], field: str, method: str) -> Mapping[str, Any] | None:
    for c in cells:
        if c["field"] == field and c["method"] == method and "param" not in c:
            return c
    return None


def _salt(*names: str) -> list[int]:
    return [int.from_bytes(n.encode(), "big") % (2**63) for n in names]


def sr_diff(
    cells: Sequence[Mapping[str, Any]], fa: str, a: str, fb: str, b: str, seed: int
) -> Comparison:
    """Pooled sr of (fa, a) minus (fb, b), resampling the shared seed indices."""
    ca, cb = _cell(cells, fa, a), _cell(cells, fb, b)
    label = f"{fa}: {a} − {b} sr" if fa == fb else f"{a}: {fa} − {fb} sr"
    if ca is None or cb is None:
        return Comparison(label, None, None, None, True)
    n = min(len(ca["seeds"]), len(cb["seeds"]))
    num_a, den_a = _counts(ca, n)
    num_b, den_b = _counts(cb, n)
    d = paired_ratio_difference(
        num_a, den_a, num_b, den_b, bootstrap_rng(seed, 11, *_salt(fa, a, fb, b))
    )
    return Comparison(label, d["diff"], d["ci95_lo"], d["ci95_hi"], True)


def _counts(c: Mapping[str, Any], n: int) -> tuple[list[float], list[float]]:
    if "successes_per_run" in c and "trackouts_per_run" in c:
        return list(c["successes_per_run"][:n]), list(c["trackouts_per_run"][:n])
    raise KeyError("summary cell lacks successes_per_run / trackouts_per_run")


def mean_diff(
    cells: Sequence[Mapping[str, Any]],
    key: str,
    pairs: Sequence[tuple[str, str, str, str]],
    seed: int,
    label: str,
) -> Comparison:
    """Mean over (field, seed) of a per-run value (``cys_per_run``, ``rdo_per_run``) of A minus B;
    ``pairs`` lists (field A, method A, field B, method B), pooled together."""
    xs: list[float | None] = []
    ys: list[float | None] = []
    for fa, a, fb, b in pairs:
        ca, cb = _cell(cells, fa, a), _cell(cells, fb, b)
        if ca is None or cb is None:
            continue
        n = min(len(ca[key]), len(cb[key]))
        xs += ca[key][:n]
        ys += cb[key][:n]
    if not xs:
        return Comparison(label, None, None, None, False)
    d = paired_mean_difference(xs, ys, bootstrap_rng(seed, 12, *_salt(label)))
    return Comparison(label, d["diff"], d["ci95_lo"], d["ci95_hi"], False)


def findings(summary: Mapping[str, Any]) -> list[Finding]:
    cells: list[Mapping[str, Any]] = summary["cells"]
    seed = int(summary["config"].get("seed", 0))
    fields = [f for f in ("M", "S", "N") if any(c["field"] == f for c in cells)]
    out: list[Finding] = []
    out.append(
        Finding(
            "cVTF has the highest sr in every field",
            "cVTF " + " / ".join(f"{100 * PAPER_SR[(f, 'cvtf')]:.2f} %" for f in ("M", "S", "N")),
            tuple(
                sr_diff(cells, f, "cvtf", f, m, seed)
                for f in fields
                for m in ("bus", "rbus", "vtf")
            ),
        )
    )
    out.append(
        Finding(
            "BUS and rBUS are alike",
            "alike in every field",
            tuple(sr_diff(cells, f, "rbus", f, "bus", seed) for f in fields),
            sense="alike",
        )
    )
    out.append(
        Finding(
            "every method does better in M than in S and N",
            "all four methods",
            tuple(
                sr_diff(cells, "M", m, f, m, seed)
                for m in ("bus", "rbus", "vtf", "cvtf")
                for f in ("S", "N")
                if f in fields
            ),
        )
    )
    out.append(
        Finding(
            "VTF beats BUS and rBUS in S and N",
            "S and N",
            tuple(
                sr_diff(cells, f, "vtf", f, b, seed)
                for f in ("S", "N")
                if f in fields
                for b in ("bus", "rbus")
            ),
        )
    )
    order = ("cvtf", "vtf", "rbus", "bus")
    paper_cys = ", ".join(f"{m} {PAPER_CYS_MEAN_ALL_FIELDS[m]:.2f}" for m in order)
    out.append(
        Finding(
            "mean cys over all fields: cVTF < VTF < rBUS < BUS",
            paper_cys,
            tuple(
                mean_diff(
                    cells,
                    "cys_per_run",
                    [(f, b, f, a) for f in fields],
                    seed,
                    f"all fields: {b} − {a} cys",
                )
                for a, b in itertools.pairwise(order)
            ),
        )
    )
    paper_rdo = "; ".join(
        f"{f}: " + ", ".join(f"{m} {PAPER_RDO[(f, m)]:.2f}" for m in ("bus", "vtf", "cvtf"))
        for f in ("M", "S", "N")
    )
    out.append(
        Finding(
            "rdo of VTF and cVTF above BUS and rBUS in every field (Table 1)",
            paper_rdo,
            tuple(
                mean_diff(cells, "rdo_per_run", [(f, a, f, b)], seed, f"{f}: {a} − {b} rdo")
                for f in fields
                for a in ("vtf", "cvtf")
                for b in ("bus", "rbus")
            ),
        )
    )
    out.append(
        Finding(
            "learning beats the stay control (design §3.7; not in the paper)",
            "–",
            tuple(sr_diff(cells, f, a, f, "stay", seed) for f in fields for a in ("vtf", "cvtf")),
        )
    )
    return out
