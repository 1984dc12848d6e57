"""End to end over Zenoh: the real world simulator process and the robot-agent process.

``python -m services.world_sim`` runs a lock-step run in field M; ``python -m services.robot_agent
--robots 0-3`` drives its four robots (cVTF: with a VT store replica process). The test starts
the run with a ``run/<run>/start`` query, listens to the events, the truth frames and the end,
and checks: the run ends with every robot home, no robot touches another, every robot's events
arrive, and the Track-Outs equal the in-process wiring's for the same seed.
"""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
from agent_runs import behaviour_key, inproc, record_key, robots_alive
from conftest import Router, ServiceProcess, bus_settings

from protocol import decode
from protocol.batch import TRUTH_KINDS, truth_frames
from protocol.messages import (
    BehaviourEvent,
    ErrorReply,
    RobotFinished,
    RunAccepted,
    RunEnded,
    RunRequest,
    TrackOutRecord,
    TruthFrame,
)
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

RUN_TIMEOUT_S = 120.0
EVENT_TIMEOUT_S = 20.0


@pytest.fixture
def system(spawn: Callable[..., ServiceProcess], router: Router) -> Router:
    spawn("services.world_sim", "--connect", router.endpoint, "--id", "simw", name="world_sim")
    spawn("services.robot_agent", "--robots", "0-3", "--connect", router.endpoint, "--id", "ra")
    return router


async def run_over_bus(
    bus: Bus, request: RunRequest, expect: tuple[int, int]
) -> tuple[RunEnded, list[TrackOutRecord], list[BehaviourEvent], int]:
    keys = bus.keys
    run = request.run
    records: list[TrackOutRecord] = []
    behaviours: list[BehaviourEvent] = []
    errors: list[ErrorReply] = []
    touches = 0
    ended: asyncio.Future[RunEnded] = asyncio.get_running_loop().create_future()
    progress = asyncio.Event()
    async with (
        bus.subscribe(keys.event(run, "*"), maxsize=65536) as events,
        bus.subscribe(keys.truth(run), maxsize=65536) as truth,
        bus.subscribe(keys.run_end(run), maxsize=16) as end,
    ):

        async def take_events() -> None:
            async for s in events:
                e = decode(s.payload, [BehaviourEvent, TrackOutRecord, RobotFinished, ErrorReply])
                if isinstance(e, TrackOutRecord):
                    records.append(e)
                elif isinstance(e, BehaviourEvent):
                    behaviours.append(e)
                elif isinstance(e, ErrorReply):
                    errors.append(e)
                progress.set()

        async def take_truth() -> None:
            nonlocal touches
            async for s in truth:
                for frame in truth_frames(decode(s.payload, TRUTH_KINDS)):
                    if isinstance(frame, TruthFrame):
                        touches += sum(1 for c in frame.collisions if c.b is not None)

        async def take_end() -> None:
            s = await end.get()
            ended.set_result(decode(s.payload, [RunEnded]))

        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(f()) for f in (take_events, take_truth, take_end)]
            await bus.wait_queryables(keys.run_start(run), timeout_s=10.0)
            replies = await bus.query(
                keys.run_start(run), payload=request, timeout_s=10.0, target="best"
            )
            assert [decode(r.payload, [RunAccepted, ErrorReply]) for r in replies if r.ok] == [
                RunAccepted(run=run, sim="simw")
            ]
            async with asyncio.timeout(RUN_TIMEOUT_S):
                result = await ended
            n_records, n_behaviours = expect
            async with asyncio.timeout(EVENT_TIMEOUT_S):
                while len(records) < n_records or len(behaviours) < n_behaviours:
                    progress.clear()
                    await progress.wait()  # events still in flight after the end
            for t in tasks:
                t.cancel()
    assert errors == []
    return result, records, behaviours, touches


@pytest.mark.parametrize("method", ["bus", "rbus", "vtf", "cvtf+"])
async def test_four_agents_complete_a_run_with_the_simulator(
    system: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path, method: str
) -> None:
    if method == "cvtf+":
        spawn(
            "services.vt_store",
            "--replica-id",
            "r0",
            "--connect",
            system.endpoint,
            "--data",
            str(tmp_path / "r0.sqlite"),
            name="vt_store r0",
        )
    request = RunRequest(run=f"ws-{method.replace('+', 'p')}", field="M", method=method, seed=2)  # type: ignore[arg-type]
    ref_records, ref_behaviours = inproc(request)
    async with Bus(bus_settings(system.endpoint)) as bus:
        await robots_alive(bus, 4)
        ended, records, behaviours, touches = await run_over_bus(
            bus, request, (len(ref_records), len(ref_behaviours))
        )
    assert ended.reason == "all_home"
    assert ended.dropped == []
    assert touches == 0
    assert {e.robot for e in behaviours if e.old == "wait"} == {0, 1, 2, 3}
    assert Counter(r.outcome for r in records)["success"] >= 1
    assert sorted(records, key=record_key) == sorted(ref_records, key=record_key)
    assert sorted(behaviours, key=behaviour_key) == sorted(ref_behaviours, key=behaviour_key)


async def test_batched_and_per_robot_hosts_in_one_run(
    spawn: Callable[..., ServiceProcess], router: Router
) -> None:
    """A crowd of 28: robots 0-23 in one process on the batched cycle (one ObservationBatch in,
    one CommandBatch out per cycle, camera tracks shared by its robots and the potential field
    fed only the neighbours in reach), robots 24-27 in another on per-robot messages. Every
    robot's Track-Outs, behaviour changes and the truth equal the in-process run's."""
    spawn("services.world_sim", "--connect", router.endpoint, "--id", "simw", name="world_sim")
    spawn("services.robot_agent", "--robots", "0-23", "--connect", router.endpoint, "--id", "rb")
    spawn(
        "services.robot_agent",
        *("--robots", "24-27", "--messages", "robot", "--connect", router.endpoint, "--id", "rr"),
    )
    request = RunRequest(
        run="ws-mixed", field="S", method="bus", n_robots=28, seed=5, time_limit_s=60.0
    )
    ref_records, ref_behaviours = inproc(request)
    assert len({e.robot for e in ref_behaviours}) == 28
    async with Bus(bus_settings(router.endpoint)) as bus:
        await robots_alive(bus, 28)
        ended, records, behaviours, _ = await run_over_bus(
            bus, request, (len(ref_records), len(ref_behaviours))
        )
    assert ended.dropped == []
    assert sorted(records, key=record_key) == sorted(ref_records, key=record_key)
    assert sorted(behaviours, key=behaviour_key) == sorted(ref_behaviours, key=behaviour_key)
