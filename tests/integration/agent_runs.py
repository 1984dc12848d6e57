"""Shared by the robot-agent integration tests: the in-process reference run and small waits."""

from __future__ import annotations

import asyncio

from protocol.messages import BehaviourEvent, RunRequest, TrackOutRecord
from services.experiments.inproc import run
from services.runtime import Bus


def inproc(
    request: RunRequest, abort_at: int | None = None
) -> tuple[list[TrackOutRecord], list[BehaviourEvent]]:
    """The reference: the same run in the tracker's in-process wiring (stopped on an abort),
    its Track-Out records as the robots send them: without the distances to the source, which
    only the tracker knows and fills in."""
    result = run(request, abort_at=abort_at)
    unknown = {"source_dist_start_m": None, "source_dist_end_m": None}
    return [t.model_copy(update=unknown) for t in result.trackouts], list(result.events)


async def robots_alive(bus: Bus, n: int) -> None:
    """Wait for n robot tokens (a subscription with history: liveliness snapshots can miss some)."""
    seen: set[str] = set()
    async with bus.liveliness_events(bus.keys.alive_all("robot")) as sub, asyncio.timeout(10.0):
        while len(seen) < n:
            s = await sub.get()
            if s.kind == "put":
                seen.add(s.key)


def record_key(r: TrackOutRecord) -> tuple[int, int]:
    return (r.robot, r.index)


def behaviour_key(e: BehaviourEvent) -> tuple[int, int]:
    return (e.robot, e.k)
