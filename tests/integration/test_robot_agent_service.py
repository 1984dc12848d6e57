"""The robot-agent service over real Zenoh: ``python -m services.robot_agent --robots 0-3``.

The simulator side here is a lock-step driver around the real ``World`` core (the world_sim
service's own end-to-end test with this service lives in test_robot_agent_world_sim.py): it holds a
simulator liveliness token, briefs the robots on the run, answers ``runs_brief``, publishes each cycle's
observations once the agents' subscribers match, and steps the world when every command is in.
The agents' results must equal the in-process wiring's for the same seed (docs/contracts.md).
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from agent_runs import behaviour_key, inproc, record_key, robots_alive
from conftest import Router, ServiceProcess, bus_settings

from protocol import decode
from protocol.messages import (
    BehaviourEvent,
    Command,
    ErrorReply,
    RobotFinished,
    RunEnded,
    RunRequest,
    RunStarted,
    TrackOutRecord,
)
from services.robot_agent import service as agent_service
from services.runtime import Bus, IncomingQuery
from services.world_sim.world import World

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

CYCLE_TIMEOUT_S = 20.0


@dataclass
class Outcome:
    ended: RunEnded
    records: list[TrackOutRecord] = field(default_factory=list)
    behaviours: list[BehaviourEvent] = field(default_factory=list)
    errors: list[ErrorReply] = field(default_factory=list)
    robot_collisions: int = 0
    wall_contacts: int = 0


async def drive(
    bus: Bus,
    request: RunRequest,
    *,
    sim: str = "simt",
    announce: bool = True,
    abort_at: int | None = None,
    on_started: Callable[[RunStarted], None] | None = None,
    expect: tuple[int, int],
) -> Outcome:
    """Run ``request`` in lock-step with the agents on the bus; return what they published."""
    keys = bus.keys
    world = World(request, sim_id=sim)
    started = world.started
    run = request.run
    events: asyncio.Queue[object] = asyncio.Queue()

    async def runs_active(q: IncomingQuery) -> None:
        q.reply(keys.runs_brief(sim), started.briefing())

    async with (
        bus.subscribe(keys.cmd(run, "*"), maxsize=4096) as cmds,
        bus.subscribe(keys.event(run, "*"), maxsize=65536) as evs,
        bus.queryable(keys.runs_brief(sim), runs_active),
    ):

        async def pump() -> None:
            async for s in evs:
                events.put_nowait(
                    decode(s.payload, [BehaviourEvent, TrackOutRecord, RobotFinished, ErrorReply])
                )

        pump_task = asyncio.create_task(pump())
        try:
            if on_started is not None:
                on_started(started)
            if announce:
                await bus.publish(keys.run_brief(run), started.briefing())
            for r in started.robots:
                await bus.wait_subscribers(keys.obs(run, r.robot), timeout_s=CYCLE_TIMEOUT_S)
            obs = world.reset()
            out_robot, out_wall = 0, 0
            while world.ended is None:
                k = obs[0].k if obs else world.k
                if abort_at is not None and k >= abort_at:
                    world.abort("test abort")
                    break
                for o in obs:
                    await bus.publish(keys.obs(run, o.robot), o, express=True)
                want = {o.robot for o in obs}
                got: dict[int, Command] = {}
                async with asyncio.timeout(CYCLE_TIMEOUT_S):
                    while set(got) != want:
                        c = decode((await cmds.get()).payload, [Command])
                        if c.k == k:
                            got[c.robot] = c
                obs, truth = world.step(got)
                out_robot += sum(1 for c in truth.collisions if c.b is not None)
                out_wall += sum(1 for c in truth.collisions if c.b is None)
            ended = world.ended
            assert ended is not None
            await bus.publish(keys.run_end(run), ended)
            out = Outcome(ended, robot_collisions=out_robot, wall_contacts=out_wall)
            await _collect(events, out, expect)
            return out
        finally:
            pump_task.cancel()


async def _collect(events: asyncio.Queue[object], out: Outcome, expect: tuple[int, int]) -> None:
    """Take events until the expected numbers of records and behaviour events are in."""
    n_records, n_behaviours = expect
    while len(out.records) < n_records or len(out.behaviours) < n_behaviours:
        try:
            async with asyncio.timeout(CYCLE_TIMEOUT_S):
                e = await events.get()
        except TimeoutError:
            raise AssertionError(
                f"events stopped at {len(out.records)} of {n_records} records and "
                f"{len(out.behaviours)} of {n_behaviours} behaviour events"
            ) from None
        if isinstance(e, TrackOutRecord):
            out.records.append(e)
        elif isinstance(e, BehaviourEvent):
            out.behaviours.append(e)
        elif isinstance(e, ErrorReply):
            out.errors.append(e)


@pytest.fixture
def agents(spawn: Callable[..., ServiceProcess], router: Router) -> ServiceProcess:
    return spawn(
        "services.robot_agent",
        "--robots",
        "0-3",
        "--messages",
        "robot",
        "--connect",
        router.endpoint,
        "--id",
        "ra",
    )


@pytest.mark.parametrize("method", ["bus", "rbus", "vtf"])
async def test_four_agents_complete_a_run_in_field_m(
    router: Router, agents: ServiceProcess, method: str
) -> None:
    request = RunRequest(run=f"it-{method}", field="M", method=method, seed=2, time_limit_s=300.0)  # type: ignore[arg-type]
    records, behaviours = inproc(request)
    async with Bus(bus_settings(router.endpoint)) as bus:
        await robots_alive(bus, 4)
        sim_token = bus.token(bus.keys.alive("world_sim", "simt"))
        try:
            out = await drive(bus, request, expect=(len(records), len(behaviours)))
        finally:
            sim_token.close()
    assert out.ended.reason == "all_home"
    assert out.errors == []
    assert out.robot_collisions == 0
    assert {e.robot for e in out.behaviours if e.old == "wait"} == {0, 1, 2, 3}
    assert {e.robot for e in out.behaviours if e.new == "done"} == {0, 1, 2, 3}
    assert Counter(r.outcome for r in out.records)["success"] >= 1
    # both wirings, same seed: the same Track-Outs and behaviour changes
    assert sorted(out.records, key=record_key) == sorted(records, key=record_key)
    assert sorted(out.behaviours, key=behaviour_key) == sorted(behaviours, key=behaviour_key)


async def test_cvtf_plus_shares_one_database_over_the_bus(
    router: Router, agents: ServiceProcess, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    """cVTF+ (greedy as soon as one VT is associated): the shared database lives in a VT store
    replica process; reads, Eq. 7 deltas and inserts go over the bus, and the run equals the
    in-process one, greedy Track-Outs included."""
    spawn(
        "services.vt_store",
        "--replica-id",
        "r0",
        "--connect",
        router.endpoint,
        "--data",
        str(tmp_path / "r0.sqlite"),
        name="vt_store r0",
    )
    request = RunRequest(run="it-cvtf", field="M", method="cvtf+", seed=2, time_limit_s=300.0)
    records, behaviours = inproc(request)
    assert any(r.branch == "greedy" for r in records)
    async with Bus(bus_settings(router.endpoint)) as bus:
        await robots_alive(bus, 4)
        sim_token = bus.token(bus.keys.alive("world_sim", "simt"))
        try:
            out = await drive(bus, request, expect=(len(records), len(behaviours)))
        finally:
            sim_token.close()
    assert out.ended.reason == "all_home"
    assert out.errors == []
    assert sorted(out.records, key=record_key) == sorted(records, key=record_key)


async def test_late_join_abort_and_next_run(
    router: Router, spawn: Callable[..., ServiceProcess]
) -> None:
    """A run already going when the service starts is joined through runs_active; an abort
    ends it with "cut" records for Track-Outs under way; the same process then completes the
    next run."""
    first = RunRequest(run="it-abort", field="M", method="vtf", seed=3, time_limit_s=300.0)
    second = RunRequest(run="it-next", field="M", method="bus", seed=6, time_limit_s=300.0)
    rec1, beh1 = inproc(first, abort_at=60)
    rec2, beh2 = inproc(second)
    assert any(r.outcome == "cut" for r in rec1), "pick an abort cycle inside some Track-Out"
    async with Bus(bus_settings(router.endpoint)) as bus:
        sim_token = bus.token(bus.keys.alive("world_sim", "simt"))
        try:

            def start_agents(_: RunStarted) -> None:
                spawn(
                    "services.robot_agent",
                    "--robots",
                    "0-3",
                    "--messages",
                    "robot",
                    "--connect",
                    router.endpoint,
                )

            aborted = await drive(
                bus,
                first,
                announce=False,
                abort_at=60,
                on_started=start_agents,
                expect=(len(rec1), len(beh1)),
            )
            nxt = await drive(bus, second, expect=(len(rec2), len(beh2)))
        finally:
            sim_token.close()
    assert aborted.ended.reason == "aborted"
    assert sorted(aborted.records, key=record_key) == sorted(rec1, key=record_key)
    assert nxt.ended.reason == "all_home"
    assert sorted(nxt.records, key=record_key) == sorted(rec2, key=record_key)
    assert nxt.errors == []


async def test_an_agent_started_before_its_simulator_joins_the_first_run_at_once(
    router: Router, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The host's look for runs already going must not hold the announcement of the first one.

    It waits for each simulator's own runs_brief key: a querier on the wildcard key never
    matched a simulator's queryable (zenoh 1.10.2), so the wait always ran to its timeout and
    the first run of a deployment waited for it. The timeout is made longer than the test's
    bound here, so the old wait cannot pass."""
    monkeypatch.setattr(agent_service, "ACTIVE_QUERY_TIMEOUT_S", 60.0)
    request = RunRequest(run="it-first", field="S", method="bus", seed=3)
    started = World(request, sim_id="simt").started

    class Joined(Exception):
        """Leaves the task group, which cancels the host's tasks."""

    async def no_runs(q: IncomingQuery) -> None:
        return  # none going: no reply

    async def scenario(agents_bus: Bus, sim_bus: Bus, tg: asyncio.TaskGroup) -> None:
        keys = sim_bus.keys
        log = logging.getLogger("test.agent")
        host = agent_service.AgentHost(agents_bus, agents_bus.keys, [0, 1, 2, 3], log, tg)
        tg.create_task(host.serve())
        await asyncio.sleep(0.3)  # the host is looking for runs; no simulator is up yet
        async with sim_bus.queryable(keys.runs_brief("simt"), no_runs):
            token = sim_bus.token(keys.alive("world_sim", "simt"))  # after its queryables
            try:
                await sim_bus.wait_subscribers(keys.run_brief(request.run), timeout_s=10.0)
                await sim_bus.publish(keys.run_brief(request.run), started.briefing())
                # Joined: its robots listen for their observations.
                await sim_bus.wait_subscribers(keys.obs(request.run, 0), timeout_s=15.0)
            finally:
                token.close()
        raise Joined

    async with (
        Bus(bus_settings(router.endpoint)) as agents_bus,
        Bus(bus_settings(router.endpoint)) as sim_bus,
    ):
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(scenario(agents_bus, sim_bus, tg))
        except* Joined:
            pass
