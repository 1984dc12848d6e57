"""A watcher's queue: never more than its bound, never blocks, and a drained watcher is up to date."""

from __future__ import annotations

import asyncio

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from services.viewer.clients import ClientQueue


class WatcherMachine(RuleBasedStateMachine):
    """The picture is a count of Track-Outs; an update says "one more", a snapshot the total.

    However updates and reads interleave (a slow page reads rarely, a fast one often), a watcher
    that has read everything queued shows the true total: an update may be dropped only if a
    snapshot that already counts it comes instead (a plain drop-oldest queue fails this)."""

    def __init__(self) -> None:
        super().__init__()
        self.total = 0
        self.q = ClientQueue(lambda: f"snap:{self.total}", maxsize=4)
        self.view: int | None = None

    def _read(self) -> bool:
        msg = self.q.take()
        if msg is None:
            return False
        what, value = msg.split(":")
        if what == "snap":
            self.view = int(value)
        else:
            assert self.view is not None, "the first message a watcher gets is a snapshot"
            self.view += int(value)
        return True

    @rule(n=st.integers(1, 9))
    def trackouts_happen(self, n: int) -> None:
        for _ in range(n):
            self.total += 1
            self.q.offer("add:1")

    @rule()
    def read_one(self) -> None:
        self._read()

    @rule()
    def drain(self) -> None:
        while self._read():
            pass
        assert self.view == self.total

    @rule()
    def new_run_under_the_same_name(self) -> None:
        self.total = 0
        self.q.resync()

    @invariant()
    def bounded(self) -> None:
        assert len(self.q._buf) <= 4


TestWatcher = WatcherMachine.TestCase
TestWatcher.settings = settings(max_examples=150, stateful_step_count=40, deadline=None)


def test_overflow_drops_the_backlog_and_resends_the_picture() -> None:
    now = [0]
    q = ClientQueue(lambda: f"snap:{now[0]}", maxsize=3)
    assert q.take() == "snap:0"
    for i in range(1, 5):
        now[0] = i
        q.offer(f"upd:{i}")
    assert q.dropped == 4
    assert q.resyncs == 1
    assert q.take() == "snap:4"
    assert q.take() is None


async def test_next_waits_for_an_update_and_ends_on_close() -> None:
    q = ClientQueue(lambda: "snap", maxsize=3)
    assert await q.next() == "snap"
    waiter = asyncio.create_task(q.next())
    await asyncio.sleep(0)
    assert not waiter.done()
    q.offer("upd")
    assert await asyncio.wait_for(waiter, 5.0) == "upd"
    q.close()
    with pytest.raises(EOFError):
        await asyncio.wait_for(q.next(), 5.0)
