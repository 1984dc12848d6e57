"""The thread-to-asyncio bridge under every subscription: a bounded deque with coalesced wake-ups.

A foreign thread (zenoh-python's callback thread for ``drop_oldest`` subscriptions, or the
subscription's own drain thread, which hands over whole batches with ``put_many``, for ``block``)
appends to a deque and, if no wake-up is pending, schedules exactly one
``loop.call_soon_threadsafe`` (one self-pipe write per burst, not per sample: per-sample wake-ups
measured 3-6x slower, notes 1.6).
When the deque is full the channel's policy decides:

- ``drop_oldest``: the oldest item goes (poses: only the newest matters); drops are counted.
- ``block``: the zenoh thread waits for room, which pushes back into Zenoh and, with blocking
  congestion control, onto the publisher; nothing is ever dropped (commands, store operations).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import threading
from collections.abc import AsyncIterator
from typing import Generic, Literal, TypeVar

T = TypeVar("T")

Policy = Literal["drop_oldest", "block"]

# How often a blocked producer re-checks whether the bridge was closed, s.
_BLOCK_POLL_S = 0.1


class Bridge(Generic[T]):
    """Items handed from foreign threads to one asyncio consumer, at most ``maxsize`` queued."""

    def __init__(self, loop: asyncio.AbstractEventLoop, *, policy: Policy, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        if policy not in ("drop_oldest", "block"):
            raise ValueError(f"policy must be 'drop_oldest' or 'block', got {policy!r}")
        self._loop = loop
        self._policy = policy
        self._maxsize = maxsize
        self._buf: collections.deque[T] = collections.deque()
        self._event = asyncio.Event()
        self._pending = False
        self._closed = False
        self._room = threading.Condition()
        self._producer_waiting = False
        self.dropped = 0  # items lost to drop_oldest
        self.received = 0

    # -- producer side (any thread) -------------------------------------------------------------
    def put(self, item: T) -> None:
        if self._closed:
            return
        if len(self._buf) >= self._maxsize:
            if self._policy == "drop_oldest":
                try:
                    self._buf.popleft()
                    self.dropped += 1
                except IndexError:
                    pass
            else:
                with self._room:
                    self._producer_waiting = True
                    while len(self._buf) >= self._maxsize and not self._closed:
                        self._room.wait(_BLOCK_POLL_S)
                    self._producer_waiting = False
                if self._closed:
                    return
        self._buf.append(item)
        self.received += 1
        if not self._pending:
            self._pending = True
            self._wake()

    def put_many(self, items: list[T]) -> None:
        """Append a batch (``block`` policy): waits for room as needed, one wake-up per batch."""
        if self._closed:
            return
        if len(self._buf) + len(items) > self._maxsize and self._policy == "block":
            for item in items:  # slow path: room for one at a time
                self.put(item)
            return
        if self._policy == "drop_oldest":
            overflow = len(self._buf) + len(items) - self._maxsize
            for _ in range(max(0, overflow)):
                try:
                    self._buf.popleft()
                    self.dropped += 1
                except IndexError:
                    items = items[1:]
                    self.dropped += 1
        self._buf.extend(items)
        self.received += len(items)
        if not self._pending:
            self._pending = True
            self._wake()

    def _wake(self) -> None:
        with contextlib.suppress(RuntimeError):  # the loop is closed: shutting down
            self._loop.call_soon_threadsafe(self._event.set)

    def close(self) -> None:
        """No more items; the consumer drains what is queued, then stops. Thread-safe."""
        self._closed = True
        with self._room:
            self._room.notify_all()
        self._pending = True
        self._wake()

    # -- consumer side (the loop) -------------------------------------------------------------
    def _take(self) -> T:
        item = self._buf.popleft()
        if self._producer_waiting:
            with self._room:
                self._room.notify()
        return item

    async def get(self) -> T:
        """The next item; raises ``EOFError`` once closed and drained."""
        while True:
            if self._buf:
                return self._take()
            if self._closed:
                raise EOFError("bridge closed")
            self._event.clear()
            # Clear the flag BEFORE the last look: a producer that appended after our check
            # either is seen now or schedules a fresh wake-up. No lost wake-up.
            self._pending = False
            if self._buf or self._closed:
                continue
            await self._event.wait()

    def get_nowait_batch(self, limit: int) -> list[T]:
        out: list[T] = []
        while self._buf and len(out) < limit:
            out.append(self._buf.popleft())
        if out and self._producer_waiting:
            with self._room:
                self._room.notify_all()
        return out

    async def batches(self, limit: int = 1024) -> AsyncIterator[list[T]]:
        """Everything queued at once (up to ``limit``), for consumers that can work in bulk."""
        while True:
            try:
                first = await self.get()
            except EOFError:
                return
            yield [first, *self.get_nowait_batch(limit - 1)]

    def __len__(self) -> int:
        return len(self._buf)
