"""One watcher's outgoing queue: bounded, drop-oldest, resynchronised by a snapshot.

Items are encoded JSON texts (an update is encoded once, whatever the number of watchers).

The bus side never waits for a browser: ``offer`` only appends to a bounded deque and returns.
When a watcher falls ``maxsize`` updates behind, what it missed is dropped and the queue asks for
a fresh snapshot instead (the next thing the watcher receives is the whole picture as it stands,
then updates from there), so a slow page skips frames but never draws a wrong count or misses a
Track-Out. The sender task (``next``) is the only one that waits, and it waits on the socket.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import Callable

DEFAULT_MAXSIZE = 64  # updates queued per watcher: ~30 s of a 2x paced run


class ClientQueue:
    def __init__(self, snapshot: Callable[[], str], maxsize: int = DEFAULT_MAXSIZE) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self._snapshot = snapshot
        self._maxsize = maxsize
        self._buf: collections.deque[str] = collections.deque()
        self._resync = True  # a new watcher starts from a snapshot
        self._event = asyncio.Event()
        self._event.set()
        self.dropped = 0  # updates a slow watcher never saw
        self.resyncs = 0
        self.closed = False

    def offer(self, update: str) -> None:
        """Queue one update (never blocks). Overflow drops the backlog and asks for a snapshot."""
        if self.closed:
            return
        if self._resync:
            self._event.set()
            return  # the snapshot to come already holds this update
        if len(self._buf) >= self._maxsize:
            self.dropped += len(self._buf) + 1
            self._buf.clear()
            self._resync = True
            self.resyncs += 1
        else:
            self._buf.append(update)
        self._event.set()

    def resync(self) -> None:
        """Drop what is queued: the next message is a fresh snapshot."""
        self._buf.clear()
        self._resync = True
        self._event.set()

    def take(self) -> str | None:
        """The next message to send now, or None if there is none."""
        if self._resync:
            self._resync = False
            self._buf.clear()
            return self._snapshot()
        if self._buf:
            return self._buf.popleft()
        self._event.clear()
        return None

    async def next(self) -> str:
        """Wait for the next message to send; EOFError once the queue is closed."""
        while True:
            if self.closed:
                raise EOFError("the watcher's queue was closed")
            msg = self.take()
            if msg is not None:
                return msg
            await self._event.wait()

    def close(self) -> None:
        self.closed = True
        self._event.set()
