"""sr, cys, rdo and greedy share on hand-built Track-Out records (design §5)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.tracker.metrics import (
    RunMetrics,
    cell_summary,
    run_metrics,
    trackout_rdo,
)

from .records_factory import trackout


def metrics(
    recs: list, *, seed: int = 0, reason: str = "all_home", collisions: int = 0
) -> RunMetrics:
    return run_metrics(f"run{seed}", seed, recs, collisions=collisions, end_reason=reason)


def test_rdo_is_one_for_a_straight_approach_and_sqrt2_at_45_degrees() -> None:
    straight = trackout(start=(3.0, 2.5), end=(2.5, 2.5))
    assert trackout_rdo(straight) == pytest.approx(1.0)
    # From (3, 2.5) to (2.9, 2.6): travelled 0.1*sqrt2, gain = 2.0 - |(1.9, 0.1)|.
    slanted = trackout(start=(3.0, 2.5), end=(2.9, 2.6))
    gain = 2.0 - math.hypot(1.9, 0.1)
    assert trackout_rdo(slanted) == pytest.approx(0.1 * math.sqrt(2) / gain)


def test_rdo_left_out_when_the_trackout_ends_less_than_2_cm_closer() -> None:
    assert trackout_rdo(trackout(start=(3.0, 2.5), end=(2.99, 2.5))) is None  # 1 cm closer
    assert trackout_rdo(trackout(start=(3.0, 2.5), end=(3.0, 3.5))) is None  # farther away
    assert trackout_rdo(trackout(start=(3.0, 2.5), end=(2.97, 2.5))) == pytest.approx(1.0)


def test_run_without_a_successful_trackout_has_sr_zero_and_no_cys_or_rdo() -> None:
    m = metrics([trackout(outcome="failure", t_l=18), trackout(outcome="failure", t_l=18, index=1)])
    assert (m.trackouts, m.successes, m.sr, m.cys, m.rdo) == (2, 0, 0.0, None, None)


def test_run_without_any_trackout_has_no_sr() -> None:
    m = metrics([])
    assert (m.trackouts, m.sr, m.cys) == (0, None, None)


def test_cut_trackouts_are_counted_apart_and_not_in_sr() -> None:
    m = metrics([trackout(t_l=5), trackout(outcome="cut", t_l=9, index=1)])
    assert (m.trackouts, m.successes, m.cut, m.sr) == (1, 1, 1, 1.0)


def test_cys_is_the_mean_tl_of_successes_only() -> None:
    m = metrics(
        [trackout(t_l=4), trackout(t_l=8, index=1), trackout(outcome="failure", t_l=18, index=2)]
    )
    assert m.cys == pytest.approx(6.0)
    assert m.sr == pytest.approx(2 / 3)


def test_greedy_share_counts_only_vtf_family_records() -> None:
    recs = [
        trackout(method="cvtf", branch="random"),
        trackout(method="cvtf", branch="greedy", index=1),
        trackout(method="cvtf", branch="explore", index=2, outcome="cut"),
        trackout(method="bus", branch="fixed", index=3),
    ]
    m = metrics(recs)
    assert (m.vtf_trackouts, m.epsilon_greedy, m.exploit) == (3, 2, 1)
    cell = cell_summary("S", "cvtf", [m])
    assert cell["greedy_share"] == pytest.approx(2 / 3)
    assert cell["exploit_share"] == pytest.approx(1 / 3)
    bus_cell = cell_summary("S", "bus", [metrics([trackout(method="bus")])])
    assert bus_cell["greedy_share"] is None


def test_cell_pools_sr_and_keeps_per_run_lists_aligned_with_seeds() -> None:
    good = metrics([trackout(t_l=5), trackout(t_l=7, index=1)], seed=1)
    bad = metrics([trackout(outcome="failure", t_l=18)], seed=0, reason="timeout", collisions=2)
    cell = cell_summary("M", "vtf", [good, bad])
    assert cell["seeds"] == [0, 1]
    assert (cell["runs"], cell["trackouts"], cell["successes"]) == (2, 3, 2)
    assert cell["sr"] == pytest.approx(2 / 3)
    assert cell["cys_per_run"] == [None, 6.0]
    assert cell["cys_mean"] == pytest.approx(6.0)
    assert cell["cys_median"] == pytest.approx(6.0)
    assert cell["rdo_per_run"] == [None, pytest.approx(1.0)]
    assert (cell["timeouts"], cell["collisions"]) == (1, 2)
    assert cell["sr_per_run"] == [0.0, 1.0]
    lo, hi = cell["sr_ci95"]  # type: ignore[misc]
    assert 0.0 <= lo <= 2 / 3 <= hi <= 1.0


def test_rdo_median_and_left_out_share_over_the_cell() -> None:
    recs = [
        trackout(start=(3.0, 2.5), end=(2.5, 2.5)),  # rdo 1
        trackout(start=(3.0, 2.5), end=(2.99, 2.5), index=1),  # left out
        trackout(start=(3.0, 2.5), end=(2.9, 2.6), index=2),  # rdo ~1.46
        trackout(start=(3.0, 2.5), end=(2.9, 2.9), index=3),  # rdo large
    ]
    cell = cell_summary("N", "cvtf", [metrics(recs)])
    assert cell["rdo_left_out_share"] == pytest.approx(1 / 4)
    assert cell["rdo_kept"] == 3
    assert cell["rdo_median"] == pytest.approx(trackout_rdo(recs[2]))


def test_summary_is_reproducible_and_depends_on_the_bootstrap_seed() -> None:
    runs = [
        metrics(
            [trackout(outcome="success" if (i + j) % 3 else "failure", index=j) for j in range(5)],
            seed=i,
        )
        for i in range(8)
    ]
    assert cell_summary("S", "bus", runs, seed=3) == cell_summary(
        "S", "bus", list(reversed(runs)), seed=3
    )
    assert (
        cell_summary("S", "bus", runs, seed=3)["sr_ci95"]
        != cell_summary("S", "bus", runs, seed=4)["sr_ci95"]
    )


def test_all_successes_give_a_degenerate_interval_at_one() -> None:
    cell = cell_summary("M", "bus", [metrics([trackout()], seed=i) for i in range(4)])
    assert cell["sr_ci95"] == [1.0, 1.0]


def test_cell_with_no_trackouts_has_no_sr_and_no_interval() -> None:
    cell = cell_summary("M", "stay", [metrics([], seed=0)])
    assert (cell["sr"], cell["sr_ci95"], cell["cys_mean"], cell["rdo_mean"]) == (
        None,
        None,
        None,
        None,
    )


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.lists(st.sampled_from(["success", "failure", "cut"]), max_size=6), min_size=1, max_size=8
    )
)
def test_sr_is_successes_over_completed_and_its_interval_lies_in_0_1(
    outcomes: list[list[str]],
) -> None:
    runs = [
        metrics(
            [
                trackout(outcome=o, t_l=5 if o == "success" else 18, index=j)
                for j, o in enumerate(os)
            ],
            seed=i,
        )
        for i, os in enumerate(outcomes)
    ]
    cell = cell_summary("S", "vtf", runs)
    done = sum(o != "cut" for os in outcomes for o in os)
    wins = sum(o == "success" for os in outcomes for o in os)
    assert cell["trackouts"] == done
    assert cell["sr"] == (wins / done if done else None)
    if cell["sr_ci95"] is not None:
        lo, hi = cell["sr_ci95"]  # type: ignore[misc]
        assert 0.0 <= lo <= hi <= 1.0
