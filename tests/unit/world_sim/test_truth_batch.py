"""When a run's truth frames go out: alone while rare, in order and all of them in batches."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.world_sim.truth_batch import TruthBatcher


def test_a_real_time_runs_frames_go_alone_and_at_once() -> None:
    b = TruthBatcher(max_wait_s=0.025)
    for k in range(5):
        assert b.add(b"f%d" % k, now_s=0.5 * k) == [b"f%d" % k]  # one a cycle of 0.5 s
    assert len(b) == 0
    assert b.due_s() is None


def test_a_lock_step_runs_frames_go_together_once_the_oldest_waited_long_enough() -> None:
    b = TruthBatcher(max_frames=100, max_wait_s=0.025)
    assert b.add(b"a", 0.000) == [b"a"]  # the first goes at once: nothing went for long
    assert b.add(b"b", 0.002) == []
    assert b.due_s() == pytest.approx(0.027)
    assert b.add(b"c", 0.004) == []
    assert b.add(b"d", 0.027) == [b"b", b"c", b"d"]  # b has waited 25 ms
    assert b.due_s() is None


def test_a_batch_goes_when_it_is_full_by_count_or_by_bytes() -> None:
    b = TruthBatcher(max_frames=3, max_bytes=10, max_wait_s=1.0)
    b.add(b"x", 0.0)
    assert b.add(b"1", 0.01) == []
    assert b.add(b"2", 0.02) == []
    assert b.add(b"3", 0.03) == [b"1", b"2", b"3"]
    assert b.add(b"12345", 0.04) == []
    assert b.add(b"67890", 0.05) == [b"12345", b"67890"]


def test_take_hands_over_what_is_held_and_nothing_twice() -> None:
    b = TruthBatcher(max_wait_s=1.0)
    b.add(b"a", 0.0)
    b.add(b"b", 0.1)
    assert b.take(0.2) == [b"b"]
    assert b.take(0.3) == []


def test_max_frames_one_sends_every_frame_alone() -> None:
    b = TruthBatcher(max_frames=1, max_wait_s=1.0)
    assert [b.add(b"%d" % k, 0.001 * k) for k in range(3)] == [[b"0"], [b"1"], [b"2"]]


@pytest.mark.parametrize("bad", [{"max_frames": 0}, {"max_bytes": 0}, {"max_wait_s": -1.0}])
def test_a_batcher_that_could_never_send_is_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="a batch needs"):
        TruthBatcher(**bad)  # type: ignore[arg-type]


@given(gaps=st.lists(st.floats(0.0, 0.1), max_size=200), frames=st.integers(1, 20))
@settings(max_examples=200, deadline=None)
def test_every_frame_goes_once_and_in_order_whatever_the_gaps(
    gaps: list[float], frames: int
) -> None:
    b = TruthBatcher(max_frames=frames, max_wait_s=0.025)
    sent: list[bytes] = []
    now = 0.0
    for i, gap in enumerate(gaps):
        due = b.due_s()
        if due is not None and now + gap >= due:  # the shell's timer fires first
            sent += b.take(due)
        now += gap
        sent += b.add(i.to_bytes(2, "big"), now)
        assert len(b) < frames
    sent += b.take(now)
    assert sent == [i.to_bytes(2, "big") for i in range(len(gaps))]
