"""Who is alive: a live view over liveliness tokens, with join and leave events.

Built on a liveliness subscriber declared first (without history) and one liveliness snapshot
taken after it: every change after the declaration arrives as an event and is applied on top of
the snapshot in order, so the view converges to the truth whatever the interleaving. (A snapshot
taken right after declaring a subscriber *with* history comes back empty on zenoh 1.10.2, so
history is not used.) A session that has just opened may still be receiving declarations from its
router for a few milliseconds: wait for the members you need (``wait_alive``). A
crashed process's token disappears when its links close (3-4 ms after a kill, notes 1.5); a hung
one after about one lease (``SessionSettings.lease_ms``).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncGenerator, AsyncIterator, Callable
from dataclasses import dataclass
from typing import Literal

from services.runtime.bus import Bus, Subscription


@dataclass(frozen=True, slots=True)
class MembershipEvent:
    kind: Literal["join", "leave"]
    key: str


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

    async def events(self) -> AsyncGenerator[MembershipEvent, None]:
        """Changes from now on (not the members present at entry: read ``alive`` for those)."""
        q: asyncio.Queue[MembershipEvent] = asyncio.Queue()
        self._listeners.append(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._listeners.remove(q)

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
    bus: Bus, pattern: str, *, snapshot_timeout_s: float = 2.0
) -> AsyncIterator[Membership]:
    """``async with membership(bus, bus.keys.alive_all()) as view: view.alive ...``."""
    view = Membership(pattern)
    async with bus.liveliness_events(pattern, history=False) as sub:
        for key in await bus.alive(pattern, timeout_s=snapshot_timeout_s):
            await view._apply(MembershipEvent("join", key))
        pump = asyncio.create_task(view._pump(sub), name=f"membership {pattern}")
        try:
            yield view
        finally:
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pump
