"""Fleet memory in process (design §6.2) with the learners of design §6.3 and their frozen forms
(design §6.4): what a sequence keeps, what a frozen method never writes."""

from __future__ import annotations

import pytest

from protocol.messages import RunRequest
from services.experiments.inproc import RunSetupError, run, run_sequence
from services.tracker.records import RunResult


def _sequence(method: str, n: int = 2, field: str = "S") -> list[RunRequest]:
    return [
        RunRequest(
            run=f"fm-{method}-{i}",
            field=field,
            method=method,
            seed=5300 + i,
            time_limit_s=90.0,
            memory=f"mem-{method}",
            memory_index=i,
        )
        for i in range(n)
    ]


def _decisions(results: list[RunResult]) -> list[tuple[int, int, str, float, str]]:
    return [
        (t.robot, t.k_start, t.outcome, round(t.bias_rad, 12), t.branch)
        for r in results
        for t in r.trackouts
    ]


def test_the_frozen_forms_are_one_random_policy_run_for_run() -> None:
    """vtf-frozen, cvtf-frozen, vtf-ctx-frozen and cvtf-ctx-frozen never write, so their
    databases stay empty along a sequence and all four draw the same random biases."""
    runs = {
        m: run_sequence(_sequence(m))
        for m in ("vtf-frozen", "cvtf-frozen", "vtf-ctx-frozen", "cvtf-ctx-frozen")
    }
    first = _decisions(runs["vtf-frozen"])
    assert first
    for results in runs.values():
        assert _decisions(results) == first
        assert not any(t.stored for r in results for t in r.trackouts)
        assert {t.branch for r in results for t in r.trackouts} == {"random"}


def test_a_learner_starts_the_next_run_from_what_the_sequence_stored() -> None:
    shared = run_sequence(_sequence("cvtf-ctx"))
    stored = [t for t in shared[0].trackouts if t.stored]
    assert stored
    assert all(t.outcome != "cut" for t in stored)
    # Run 1's first Track-Out already reads VTs of run 0 (a fresh run starts at random).
    first = min(shared[1].trackouts, key=lambda t: (t.k_start, t.robot))
    assert first.branch != "random"
    assert first.n_nearby > 0
    fresh = run(_sequence("cvtf-ctx")[1].model_copy(update={"memory": None, "memory_index": 0}))
    assert min(fresh.trackouts, key=lambda t: (t.k_start, t.robot)).branch == "random"


def test_a_sequence_must_be_given_in_order() -> None:
    reqs = _sequence("vtf-ctx")
    with pytest.raises(RunSetupError, match="not run 0"):
        run_sequence(list(reversed(reqs)))
