"""Who is alive: a live view over liveliness tokens, with join and leave events.

Built on a liveliness subscriber with history, declared first, plus one liveliness snapshot taken
after it; their union seeds ``alive`` and every later change is applied in order, so the view
converges whatever the interleaving. Both are needed on zenoh 1.10.2: a snapshot taken right after
declaring a history subscriber often comes back empty, and a session that has just opened (a
peer still setting up its direct links) learns of existing tokens over the next milliseconds,
which the history subscriber reports. So right after opening a session, wait for the members
you need (``wait_alive``) rather than reading ``alive`` once. A
crashed process's token disappears when its links close (3-4 ms after a kill, notes 1.5); a hung
one after about one lease (``SessionSettings.lease_ms``).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from services.runtime.handles import Subscription


class LivelinessSource(Protocol):
    """What a view needs of the bus (``Bus`` has both); kept apart so that ``bus`` may build
    views without this module importing it back."""

    async def alive(self, pattern: str, *, timeout_s: float = 2.0) -> set[str]: ...

    def liveliness_events(
        self, pattern: str, *, history: bool = True
    ) -> contextlib.AbstractAsyncContextManager[Subscription]: ...


@dataclass(frozen=True, slots=True)
class MembershipEvent:
    kind: Literal["join", "leave"]
    key: str


class EventStream:
    """Join/leave events of one listener: ``async for ev in view.events(): ...``."""

    def __init__(
        self, queue: asyncio.Queue[MembershipEvent], listeners: list[asyncio.Queue[MembershipEvent]]
    ) -> None:
        self._queue = queue
        self._listeners = listeners

    def __aiter__(self) -> EventStream:
        return self

    async def __anext__(self) -> MembershipEvent:
        return await self._queue.get()

    async def aclose(self) -> None:
        if self._queue in self._listeners:
            self._listeners.remove(self._queue)


class Membership:
    """The set of alive token keys under one pattern, kept current by a pump task."""

    def __init__(self, pattern: str) -> None:
        self.pattern = pattern
        self.alive: set[str] = set()
        self._listeners: list[asyncio.Queue[MembershipEvent]] = []
        self._changed = asyncio.Condition()

    async def _apply(self, event: MembershipEvent) -> None:
        if event.kind == "join":
            if event.key in self.alive:
                return  # a change the snapshot already reflects
            self.alive.add(event.key)
        else:
            if event.key not in self.alive:
                return
            self.alive.discard(event.key)
        for q in self._listeners:
            q.put_nowait(event)
        async with self._changed:
            self._changed.notify_all()

    async def _pump(self, sub: Subscription) -> None:
        async for sample in sub:
            await self._apply(
                MembershipEvent("join" if sample.kind == "put" else "leave", sample.key)
            )

    def events(self) -> EventStream:
        """Changes from this call on (not the members present at entry: read ``alive`` for
        those). The stream is registered here, not at its first ``anext``, so no change that
        happens in between is missed. ``aclose()`` it (or leave the view) when done."""
        q: asyncio.Queue[MembershipEvent] = asyncio.Queue()
        self._listeners.append(q)
        return EventStream(q, self._listeners)

    async def wait_for(
        self,
        predicate: Callable[[set[str]], bool],
        *,
        timeout_s: float,
        what: str = "membership change",
    ) -> set[str]:
        """Wait until ``predicate(alive)`` holds; ``TimeoutError`` naming ``what`` otherwise."""
        try:
            async with asyncio.timeout(timeout_s), self._changed:
                await self._changed.wait_for(lambda: predicate(self.alive))
        except TimeoutError:
            raise TimeoutError(
                f"{what} on {self.pattern} did not happen within {timeout_s} s; alive now: {sorted(self.alive)}"
            ) from None
        return set(self.alive)

    async def wait_alive(self, key: str, *, timeout_s: float) -> None:
        await self.wait_for(lambda a: key in a, timeout_s=timeout_s, what=f"{key} joining")

    async def wait_gone(self, key: str, *, timeout_s: float) -> None:
        await self.wait_for(lambda a: key not in a, timeout_s=timeout_s, what=f"{key} leaving")


@contextlib.asynccontextmanager
async def membership(
    bus: LivelinessSource, pattern: str, *, snapshot_timeout_s: float = 2.0
) -> AsyncIterator[Membership]:
    """``async with membership(bus, bus.keys.alive_all()) as view: view.alive ...``."""
    view = Membership(pattern)
    async with bus.liveliness_events(pattern, history=True) as sub:
        for key in await bus.alive(pattern, timeout_s=snapshot_timeout_s):
            await view._apply(MembershipEvent("join", key))
        pump = asyncio.create_task(view._pump(sub), name=f"membership {pattern}")
        try:
            yield view
        finally:
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pump
