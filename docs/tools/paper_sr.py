"""The paper's own arithmetic: how many Track-Outs its reported success rates need, and whether
VTF's greedy gate (8 VTs within 0.45 m, Fig. 5 line 2) could open in runs of that size.

1. The paper defines sr as successful over all Track-Outs of a cell (10 runs of 4 robots, its
   Section 5 and Fig. 12a) and prints three of them in its text (Section 5.2: cVTF 58.57 % in M,
   48.91 % in S, 50.13 % in N); the other bars of Fig. 12a and of Fig. 11 are in figures whose
   fractions the text does not give. A value printed to 2 decimals of a percent is consistent with
   k successes of n Track-Outs when round(100 k / n, 2) equals it; the smallest such n is a lower
   bound on the cell's Track-Outs, and the next n that is not a multiple of it says how far the
   bound can move.
2. The gate, from the study's main campaign (docs/results/main/study.json, cVTF, 30 runs per
   field): the nearby-VT count a Track-Out sees is modelled as negative binomial with mean
   c * (VTs stored earlier in the run), c fitted to the measured mean and dispersion fitted to the
   measured share with at least one nearby VT (the share with at least four checks the fit). A run
   of the paper's size is then a "joined run": consecutive simulated runs whose Track-Outs see
   every VT stored before them, which is what fleet memory (docs/design.md §6.2) measures directly.

    python docs/tools/paper_sr.py          # both tables of docs/results.md section 5
"""

from __future__ import annotations

import json
import math
from decimal import ROUND_HALF_UP, Decimal
from fractions import Fraction
from pathlib import Path

# (field, method, sr in percent as printed): paper Section 5.2.
PAPER_SR_PCT = (("M", "cvtf", "58.57"), ("S", "cvtf", "48.91"), ("N", "cvtf", "50.13"))
RUNS_PER_CELL = 10  # paper Section 5: ten CPT runs per method and field
ROBOTS = 4  # paper Section 4.1
GATE = 8  # M: VTs needed within d_th of s for the greedy branch (Fig. 5 line 2)
STUDY = Path(__file__).resolve().parents[1] / "results" / "main" / "study.json"
STUDY_RUNS = 30  # runs per cell of the main campaign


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


class GateModel:
    """Nearby VTs at a Track-Out that follows ``stored`` VTs of its (joined) run, for one field."""

    def __init__(self, cell: dict[str, float]) -> None:
        n_run = round(cell["trackouts"] / STUDY_RUNS)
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


def main() -> None:
    print(
        "| field | method | paper sr | smallest k/n | next n not a multiple | per run: Track-Outs, "
        "successes | per robot and run: Track-Outs, successes |"
    )
    print("|---|---|---|---|---|---|---|")
    smallest = {}
    for field, method, printed in PAPER_SR_PCT:
        hits = consistent(printed, 2000)
        k, n = hits[0]
        smallest[field] = (k, n)
        other = next(nn for _, nn in hits if nn % n)
        print(
            f"| {field} | {method} | {printed} % | {k}/{n} | {other} "
            f"| {n / RUNS_PER_CELL:.1f}, {k / RUNS_PER_CELL:.1f} "
            f"| {n / RUNS_PER_CELL / ROBOTS:.1f}, {k / RUNS_PER_CELL / ROBOTS:.1f} |"
        )
    cells = {(c["field"], c["method"]): c for c in json.loads(STUDY.read_text())["mechanism"]}
    print()
    print(
        "| field | our cVTF run: Track-Outs, sr | nearby VTs per stored VT | dispersion r "
        "| share >= 4 nearby: model / measured | paper-sized run: Track-Outs past the gate "
        "per cell, P(any) | Track-Outs into one database until the mean reaches 8 |"
    )
    print("|---|---|---|---|---|---|---|")
    for field, _, _ in PAPER_SR_PCT:
        cell = cells[(field, "cvtf")]
        model = GateModel(cell)
        k, n = smallest[field]
        expected, chance = model.cell_chance(round(n / RUNS_PER_CELL), k / n)
        reach = GATE / (model.c * k / n)
        print(
            f"| {field} | {cell['trackouts'] / STUDY_RUNS:.1f}, {model.sr:.1%} | {model.c:.3f} "
            f"| {model.r:.1f} | {model.check[0]:.2%} / {model.check[1]:.2%} "
            f"| {expected:.2g}, {chance:.2g} | {reach:.0f} ({reach / (cell['trackouts'] / STUDY_RUNS):.1f} of our runs) |"
        )


if __name__ == "__main__":
    main()
