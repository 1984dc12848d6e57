"""The paper's own arithmetic (docs/results.md section 5.1): how many Track-Outs its printed
success rates need, and whether VTF's greedy gate (8 VTs within 0.45 m, Fig. 5 line 2) could
open in runs of that size. Pure functions of the paper's three values and of the main campaign's
study.json; ``tables`` renders both tables of section 5.1, ``quotes`` the numbers its prose cites.

1. The paper defines sr as successful over all Track-Outs of a cell (10 runs of 4 robots, its
   Section 5 and Fig. 12a) and prints three of them in its text (Section 5.2: cVTF 58.57 % in M,
   48.91 % in S, 50.13 % in N); the other bars of Fig. 12a and of Fig. 11 are in figures whose
   fractions the text does not give. A value printed to 2 decimals of a percent is consistent with
   k successes of n Track-Outs when round(100 k / n, 2) equals it; the smallest such n is a lower
   bound on the cell's Track-Outs, and the next n that is not a multiple of it says how far the
   bound can move.
2. The gate, from the study's main campaign (cVTF, 30 runs per field): the nearby-VT count a
   Track-Out sees is modelled as negative binomial with mean c * (VTs stored earlier in the run),
   c fitted to the measured mean and dispersion fitted to the measured share with at least one
   nearby VT (the share with at least four checks the fit). A run of the paper's size is then a
   "joined run": consecutive simulated runs whose Track-Outs see every VT stored before them,
   which is what fleet memory (docs/design.md §6.2) measures directly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from fractions import Fraction
from typing import Any

# (field, method, sr in percent as printed): paper Section 5.2.
PAPER_SR_PCT = (("M", "cvtf", "58.57"), ("S", "cvtf", "48.91"), ("N", "cvtf", "50.13"))
RUNS_PER_CELL = 10  # paper Section 5: ten CPT runs per method and field
ROBOTS = 4  # paper Section 4.1
GATE = 8  # M: VTs needed within d_th of s for the greedy branch (Fig. 5 line 2)
N_MAX = 2000  # the largest cell size searched for the printed values


def rounds_to(k: int, n: int, printed: str) -> bool:
    """True when 100 k / n, rounded half up to the printed decimals, reads ``printed``."""
    places = Decimal(printed).as_tuple().exponent
    assert isinstance(places, int)
    exact = Decimal(100 * k) / Decimal(n)
    return exact.quantize(Decimal(1).scaleb(places), rounding=ROUND_HALF_UP) == Decimal(printed)


def consistent(printed: str, n_max: int) -> list[tuple[int, int]]:
    """Every (k, n), n <= n_max, whose sr prints as ``printed``, smallest n first.

    For n below 10,000 one step of k moves 100 k / n by more than the printed 0.01, so the nearest
    integer to n * sr is the only candidate k.
    """
    target = Fraction(printed) / 100
    pairs = ((round(target * n), n) for n in range(1, n_max + 1))
    return [(k, n) for k, n in pairs if rounds_to(k, n, printed)]


def nb_at_least(k: int, mean: float, r: float) -> float:
    """P(X >= k) for X negative binomial with this mean and dispersion r (variance mean + mean^2/r)."""
    if mean <= 0.0:
        return 0.0
    below = 0.0
    for j in range(k):
        log_p = (
            math.lgamma(j + r)
            - math.lgamma(r)
            - math.lgamma(j + 1)
            + r * math.log(r / (r + mean))
            + j * math.log(mean / (r + mean))
        )
        below += math.exp(log_p)
    return max(0.0, 1.0 - below)


def fittable(cell: Mapping[str, Any], runs: int) -> bool:
    """A cell the gate model can be fitted to: VTs stored, some seen nearby, runs of 2 or more."""
    return bool(cell.get("stored") and cell.get("nearby_mean") and cell["trackouts"] >= 2 * runs)


class GateModel:
    """Nearby VTs at a Track-Out that follows ``stored`` VTs of its (joined) run, for one field."""

    def __init__(self, cell: Mapping[str, Any], runs: int) -> None:
        n_run = round(cell["trackouts"] / runs)
        self.sr = cell["stored"] / cell["trackouts"]  # cVTF stores its successes
        before = [self.sr * i for i in range(n_run)]
        self.c = cell["nearby_mean"] / (sum(before) / n_run)  # nearby VTs per stored VT
        grid = [0.05 * 1.05**j for j in range(250)]
        self.r = min(grid, key=lambda r: abs(self.share(before, r, 1) - cell["nearby_ge1_share"]))
        self.check = (self.share(before, self.r, 4), cell["nearby_ge4_share"])

    def share(self, before: list[float], r: float, k: int) -> float:
        return sum(nb_at_least(k, self.c * d, r) for d in before) / len(before)

    def cell_chance(self, n_run: int, sr: float) -> tuple[float, float]:
        """(expected Track-Outs of a 10-run cell past the gate, P(at least one)) at that run size."""
        p = [nb_at_least(GATE, self.c * sr * i, self.r) for i in range(n_run)]
        none = math.prod(1.0 - q for q in p) ** RUNS_PER_CELL
        return RUNS_PER_CELL * sum(p), 1.0 - none


@dataclass(frozen=True)
class PaperCell:
    """One printed paper value and the smallest cell behind it."""

    field: str
    method: str
    printed: str
    k: int
    n: int
    next_n: int  # the smallest n that prints the same and is not a multiple of n


@dataclass(frozen=True)
class GateRow:
    field: str
    trackouts_per_run: float  # ours, cVTF, main campaign
    model: GateModel
    expected: float  # Track-Outs past the gate in a paper-sized cell
    chance: float  # P(any Track-Out of that cell past the gate)
    reach: float  # Track-Outs into one database until the mean nearby count reaches GATE


def paper_cells() -> list[PaperCell]:
    out = []
    for field, method, printed in PAPER_SR_PCT:
        hits = consistent(printed, N_MAX)
        k, n = hits[0]
        other = next(nn for _, nn in hits if nn % n)
        out.append(PaperCell(field, method, printed, k, n, other))
    return out


def gate_rows(study: Mapping[str, Any], runs: int) -> list[GateRow]:
    """The gate model per field from the main campaign's study.json (``runs`` per cell)."""
    cells = {(c["field"], c["method"]): c for c in study["mechanism"]}
    rows = []
    for p in paper_cells():
        cell = cells.get((p.field, "cvtf"))
        if cell is None or not fittable(cell, runs):
            continue
        model = GateModel(cell, runs)
        expected, chance = model.cell_chance(round(p.n / RUNS_PER_CELL), p.k / p.n)
        reach = GATE / (model.c * p.k / p.n)
        rows.append(GateRow(p.field, cell["trackouts"] / runs, model, expected, chance, reach))
    return rows


def tables(study: Mapping[str, Any], runs: int) -> tuple[list[str], list[str]]:
    """Section 5.1's two tables: the paper's smallest counts, and the gate model per field."""
    counts = [
        "| field | method | paper sr | smallest k/n | next n not a multiple | per run: Track-Outs, "
        "successes | per robot and run: Track-Outs, successes |",
        "|---|---|---|---|---|---|---|",
    ]
    counts += [
        f"| {p.field} | {p.method} | {p.printed} % | {p.k}/{p.n} | {p.next_n} "
        f"| {p.n / RUNS_PER_CELL:.1f}, {p.k / RUNS_PER_CELL:.1f} "
        f"| {p.n / RUNS_PER_CELL / ROBOTS:.1f}, {p.k / RUNS_PER_CELL / ROBOTS:.1f} |"
        for p in paper_cells()
    ]
    gate = [
        "| field | our cVTF run: Track-Outs, sr | nearby VTs per stored VT | dispersion r "
        "| share >= 4 nearby: model / measured | paper-sized run: Track-Outs past the gate "
        "per cell, P(any) | Track-Outs into one database until the mean reaches 8 |",
        "|---|---|---|---|---|---|---|",
    ]
    for g in gate_rows(study, runs):
        m = g.model
        gate.append(
            f"| {g.field} | {g.trackouts_per_run:.1f}, {m.sr:.1%} | {m.c:.3f} "
            f"| {m.r:.1f} | {m.check[0]:.2%} / {m.check[1]:.2%} "
            f"| {g.expected:.2g}, {g.chance:.2g} | {g.reach:.0f} "
            f"({g.reach / g.trackouts_per_run:.1f} of our runs) |"
        )
    return counts, gate


def quotes(study: Mapping[str, Any], runs: int) -> dict[str, str]:
    """The numbers section 5.1's prose cites, named ``paper/<field>/<what>``."""
    out: dict[str, str] = {}
    for p in paper_cells():
        pre = f"paper/{p.field}"
        out[f"{pre}/kn"] = f"{p.k}/{p.n}"
        out[f"{pre}/kn2"] = f"{2 * p.k}/{2 * p.n}"
        out[f"{pre}/kn3"] = f"{3 * p.k}/{3 * p.n}"
        out[f"{pre}/n"] = str(p.n)
        out[f"{pre}/n2"] = str(2 * p.n)
        out[f"{pre}/n3"] = str(3 * p.n)
        out[f"{pre}/next_n"] = str(p.next_n)
        out[f"{pre}/n_per_run"] = f"{p.n / RUNS_PER_CELL:.0f}"
        out[f"{pre}/n_per_robot"] = f"{p.n / RUNS_PER_CELL / ROBOTS:.1f}"
        out[f"{pre}/k_per_run"] = f"{p.k / RUNS_PER_CELL:.1f}"
        out[f"{pre}/k_per_run0"] = f"{p.k / RUNS_PER_CELL:.0f}"
        out[f"{pre}/k_per_robot"] = f"{p.k / RUNS_PER_CELL / ROBOTS:.1f}"
        out[f"{pre}/sr"] = f"{100 * p.k / p.n:.0f}"
    for g in gate_rows(study, runs):
        pre = f"paper/{g.field}"
        out[f"{pre}/ours_per_run"] = f"{g.trackouts_per_run:.0f}"
        out[f"{pre}/expected"] = f"{g.expected:.2g}"
        out[f"{pre}/chance"] = f"{g.chance:.2g}"
        out[f"{pre}/reach"] = f"{g.reach:.0f}"
        out[f"{pre}/reach_runs"] = f"{g.reach / g.trackouts_per_run:.1f}"
    return out
