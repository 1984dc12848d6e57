"""Paired bootstrap differences between two cells on common seeds."""

from __future__ import annotations

import pytest
from tracker.records_factory import trackout

from services.experiments.paired import paired_difference
from services.tracker.metrics import RunMetrics, run_metrics


def metrics(recs: list, *, seed: int = 0) -> RunMetrics:
    return run_metrics(f"run{seed}", seed, recs, collisions=0, end_reason="all_home")


def test_paired_difference_sees_a_consistent_advantage_on_common_seeds() -> None:
    # A succeeds 3 of 4 on every seed, B 1 of 4: A - B = 0.5, and never <= 0 in any resample.
    def run(seed: int, wins: int) -> RunMetrics:
        return metrics(
            [trackout(outcome="success" if j < wins else "failure", index=j) for j in range(4)],
            seed=seed,
        )

    a = [run(s, 3) for s in range(6)]
    b = [run(s, 1) for s in range(6)]
    d = paired_difference("S", "cvtf", a, "bus", b)
    assert d["seeds"] == 6
    sr = d["sr"]
    assert isinstance(sr, dict)
    assert sr["diff"] == pytest.approx(0.5)
    assert sr["p_le_0"] == 0.0
    assert sr["ci95_lo"] == pytest.approx(0.5)


def test_paired_difference_uses_only_shared_seeds() -> None:
    a = [metrics([trackout()], seed=s) for s in (0, 1, 2)]
    b = [metrics([trackout(outcome="failure", t_l=18)], seed=s) for s in (1, 2, 3)]
    assert paired_difference("M", "vtf", a, "bus", b)["seeds"] == 2
