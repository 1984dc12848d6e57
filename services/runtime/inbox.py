"""Items handed from any thread to one consumer *thread*: a bounded queue that never drops.

The bridge (services/runtime/bridge.py) hands samples to the event loop. A service whose hot
path is a plain thread (the world's cycle, services/world_sim/run.py) takes them here instead:
Zenoh's own callback thread puts each sample (``Bus.feed``), the loop puts its control items,
and the consumer blocks in ``get`` without the GIL until one comes or its timeout passes. That
skips the drain thread's hand-over to the loop and the loop's wake-up (docs/performance.md,
section 8.7).

A full inbox makes a producer wait for room (Zenoh's receive path then waits, and with blocking
congestion control so does the publisher): nothing is ever dropped. ``force=True`` appends
regardless, for the loop's own items, which must neither wait nor be lost.
"""

from __future__ import annotations

import queue
import threading
from typing import Generic, TypeVar

T = TypeVar("T")

# How often a producer waiting for room re-checks whether the inbox was closed, s.
_ROOM_POLL_S = 0.1


class Inbox(Generic[T]):
    """At most ``maxsize`` items (never None) queued for one consumer thread: producers that
    find room at once may each add one more, so the bound is soft by one item per producer."""

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self._maxsize = maxsize
        self._items: queue.SimpleQueue[T] = queue.SimpleQueue()
        self._room = threading.Condition()
        self._waiting = 0  # producers waiting for room
        self._closed = False

    def put(self, item: T, *, force: bool = False) -> None:
        """Queue ``item``; wait while the inbox is full unless ``force``. Once closed, items
        are discarded (nobody will take them)."""
        if self._closed:
            return
        if not force and self._items.qsize() >= self._maxsize:
            with self._room:
                self._waiting += 1
                try:
                    while self._items.qsize() >= self._maxsize and not self._closed:
                        self._room.wait(_ROOM_POLL_S)
                finally:
                    self._waiting -= 1
            if self._closed:
                return
        self._items.put(item)

    def get(self, timeout_s: float | None) -> T | None:
        """The next item, or None once ``timeout_s`` has passed without one (None: wait as long
        as it takes)."""
        try:
            item = self._items.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if self._waiting:
            with self._room:
                self._room.notify()
        return item

    def close(self) -> None:
        """Release waiting producers and discard what comes later. Thread-safe."""
        self._closed = True
        with self._room:
            self._room.notify_all()

    def __len__(self) -> int:
        return self._items.qsize()
