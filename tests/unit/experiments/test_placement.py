"""Which simulator runs the next run: runs one at a time alternate, concurrent ones spread."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from services.experiments.placement import Placement


def test_runs_one_at_a_time_alternate_over_the_simulators() -> None:
    p = Placement()
    got = []
    for _ in range(4):
        sim = p.take(["sim1", "sim0"])
        got.append(sim)
        p.release(sim)
    assert got == ["sim0", "sim1", "sim0", "sim1"]


def test_no_live_simulator_leaves_the_choice_to_the_bus() -> None:
    p = Placement()
    assert p.take([]) is None
    p.release(None)  # harmless


@given(n_sims=st.integers(1, 4), ops=st.lists(st.booleans(), max_size=40))
def test_each_run_goes_to_a_least_loaded_simulator(n_sims: int, ops: list[bool]) -> None:
    """Whatever order runs start and end in, a new run goes to a simulator with the fewest
    runs under way, and the counts are the runs not yet released."""
    p = Placement()
    sims = [f"sim{i}" for i in range(n_sims)]
    running: list[str] = []
    for take in ops:
        if take or not running:
            before = {s: p.under_way[s] for s in sims}
            sim = p.take(sims)
            assert sim is not None
            assert before[sim] == min(before.values())
            running.append(sim)
        else:
            p.release(running.pop(0))
        assert {s: p.under_way[s] for s in sims} == {s: running.count(s) for s in sims}
