"""Which world simulator runs the next run of a campaign (docs/experiments.md, Placement).

A start query to ``run/<run>/start`` is answered by the nearest simulator, so with several
simulators every run went to the same one (measured: the second simulator of
``bench/campaign_ratio.py --sims 2`` used 0.1 CPU-s of a campaign's 40). Run control therefore
asks one simulator by name (``sim/<sim>/run/<run>/start``), chosen here: the live simulator with
the fewest of this runner's runs under way, then the one started least recently, then by name,
so that runs one at a time alternate and concurrent ones spread.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field


@dataclass
class Placement:
    under_way: Counter[str] = field(default_factory=Counter)
    last_start: dict[str, int] = field(default_factory=dict)  # sim -> its latest start's number
    starts: int = 0

    def take(self, live: Iterable[str]) -> str | None:
        """The simulator for one more run (None: no simulator is known to be live)."""
        sims = sorted(set(live))
        if not sims:
            return None
        sim = min(sims, key=lambda s: (self.under_way[s], self.last_start.get(s, -1), s))
        self.under_way[sim] += 1
        self.starts += 1
        self.last_start[sim] = self.starts
        return sim

    def release(self, sim: str | None) -> None:
        """The run ``take`` placed on ``sim`` is over (ended, failed or never started)."""
        if sim is not None and self.under_way[sim] > 0:
            self.under_way[sim] -= 1
