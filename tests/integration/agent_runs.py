"""Shared by the robot-agent integration tests: the in-process reference run and small waits."""

from __future__ import annotations

import asyncio

from protocol.messages import BehaviourEvent, RunRequest, TrackOutRecord
from services.robot_agent import Agent, AgentParams
from services.runtime import Bus
from services.seeding import robot_rng
from services.vt_store import InprocStore
from services.world_sim.world import World


def inproc(
    request: RunRequest, abort_at: int | None = None
) -> tuple[list[TrackOutRecord], list[BehaviourEvent]]:
    """The same run wired in one process (contracts order), stopped like ``drive`` on an abort."""
    world = World(request, sim_id="simt")
    started = world.started
    params = AgentParams.from_params(request.params, request.method)
    store = InprocStore(capacity=params.fifo_n)
    agents = {
        r.robot: Agent(
            started,
            r.robot,
            params,
            robot_rng(request.seed, r.robot),
            (started.vt_db if params.shared_db else None) or f"{request.run}-r{r.robot}",
        )
        for r in started.robots
    }
    records: list[TrackOutRecord] = []
    behaviours: list[BehaviourEvent] = []
    obs = world.reset()
    while world.ended is None:
        if abort_at is not None and obs and obs[0].k >= abort_at:
            world.abort("test abort")
            break
        cmds = {}
        for o in obs:
            a = agents[o.robot]
            reads = {q: store.near(a.db or "", q.x, q.y, q.r, k=o.k) for q in a.reads_for(o)}
            step = a.step(o, reads)
            if step.writes is not None:
                store.write(a.db or "", step.writes)
            cmds[o.robot] = step.command
            for e in step.events:
                (records if isinstance(e, TrackOutRecord) else behaviours).append(e)
        obs, _ = world.step(cmds)
    assert world.ended is not None
    for a in agents.values():
        records.extend(e for e in a.finish(world.ended.k) if isinstance(e, TrackOutRecord))
    return records, behaviours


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
