"""The world-simulator service over real Zenoh: ``python -m services.world_sim``.

A test client plays four dummy robots (liveliness tokens ``alive/robot/<i>``, a fixed command
answering every observation) through short lock-step runs and checks observations, truth frames,
drops, refusals, ``runs_active`` and the run's end; SIGTERM ends the process with exit code 0.
"""

from __future__ import annotations

import asyncio
from collections import defaultdict
from collections.abc import Callable
from typing import cast

import pytest
from conftest import Router, ServiceProcess, bus_settings

from protocol import decode
from protocol.batch import TRUTH_KINDS, truth_frames
from protocol.messages import (
    AbortRun,
    Command,
    ErrorReply,
    Observation,
    RobotDropped,
    RunAccepted,
    RunEnded,
    RunRequest,
    RunStarted,
    TruthFrame,
)
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


class _Skip(Exception):
    """Raised by an ``on_obs`` hook: this robot does not answer this observation."""


def start_sim(spawn: Callable[..., ServiceProcess], router: Router, *extra: str) -> ServiceProcess:
    return spawn(
        "services.world_sim",
        "--connect",
        router.endpoint,
        "--id",
        "simT",
        "--join-timeout-s",
        "1.5",
        "--subscriber-timeout-s",
        "3",
        *extra,
    )


def request(run: str, **kw: object) -> RunRequest:
    base: dict[str, object] = {
        "run": run,
        "field": "S",
        "method": "bus",
        "n_robots": 4,
        "seed": 11,
        "time_limit_s": 4.0,
        "world": {"spin_up_s": 5.0},
    }
    base.update(kw)
    return RunRequest.model_validate(base)


async def start(bus: Bus, req: RunRequest) -> RunAccepted | ErrorReply:
    await bus.wait_queryables(bus.keys.run_start(req.run), timeout_s=10.0)
    replies = await bus.query(bus.keys.run_start(req.run), payload=req, timeout_s=10.0)
    assert len(replies) == 1
    return cast(RunAccepted | ErrorReply, decode(replies[0].payload, [RunAccepted, ErrorReply]))


async def play(
    bus: Bus,
    req: RunRequest,
    robots: list[int],
    on_obs: Callable[[Observation], None] | None = None,
) -> tuple[RunStarted, dict[int, list[int]], list[TruthFrame | RobotDropped], RunEnded]:
    """Run ``req`` with dummy robots answering every observation; return what was seen."""
    keys = bus.keys
    seen: dict[int, list[int]] = defaultdict(list)
    truth: list[TruthFrame | RobotDropped] = []
    async with (
        bus.subscribe(keys.run_announce(req.run)) as ann,
        bus.subscribe(keys.obs(req.run, "*"), maxsize=4096) as obs_sub,
        bus.subscribe(keys.truth(req.run), maxsize=4096) as truth_sub,
        bus.subscribe(keys.run_end(req.run)) as end_sub,
    ):
        reply = await start(bus, req)
        assert isinstance(reply, RunAccepted), reply
        assert reply.sim == "simT"
        started = decode((await ann.get(timeout_s=30.0)).payload, [RunStarted])

        async def answer() -> None:
            async for sample in obs_sub:
                o = decode(sample.payload, [Observation])
                seen[o.robot].append(o.k)
                if on_obs is not None:
                    try:
                        on_obs(o)
                    except _Skip:
                        continue
                cmd = Command(run=req.run, robot=o.robot, k=o.k, v_m_s=0.1, omega_rad_s=0.1)
                await bus.publish(keys.cmd(req.run, o.robot), cmd)

        async def collect() -> None:
            async for sample in truth_sub:
                truth.extend(truth_frames(decode(sample.payload, TRUTH_KINDS)))

        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(answer()), tg.create_task(collect())]
            ended = decode((await end_sub.get(timeout_s=60.0)).payload, [RunEnded])
            await asyncio.sleep(0.2)  # let the last truth frame land; nothing waits on it
            for t in tasks:
                t.cancel()
    assert sorted(seen) == sorted(robots)  # each robot played was observed, and no other
    return started, seen, truth, ended


async def test_lockstep_run_with_four_dummy_robots(
    router: Router, spawn: Callable[..., ServiceProcess]
) -> None:
    sim = start_sim(spawn, router)
    async with Bus(bus_settings(router.endpoint)) as bus:
        tokens = [bus.token(bus.keys.alive("robot", str(i))) for i in range(4)]
        # A payload that is no RunRequest is refused with a reason, and the service lives on.
        await bus.wait_queryables(bus.keys.run_start("junk"), timeout_s=10.0)
        bad = await bus.query(bus.keys.run_start("junk"), payload=b"\x93\x01", timeout_s=5.0)
        assert decode(bad[0].payload, [ErrorReply]).code == "bad_request"
        refused = await start(bus, request("r1", world={"no_such_param": 1.0}))
        assert isinstance(refused, ErrorReply)
        assert refused.code == "bad_params"
        assert "fan_period_s" in refused.message  # the valid names are listed

        active: list[RunStarted] = []

        def on_obs(o: Observation) -> None:
            if o.k == 2 and o.robot == 0:
                asyncio.get_running_loop().create_task(ask_active())
            if o.k == 1 and o.robot == 1:
                asyncio.get_running_loop().create_task(send_junk())

        async def send_junk() -> None:
            # Junk and a command for a robot not in the run: refused, counted, the run goes on.
            await bus.publish(bus.keys.cmd("r1", 1), b"\xc1")
            stray = Command(run="r1", robot=7, k=1, v_m_s=0.1, omega_rad_s=0.0)
            await bus.publish(bus.keys.cmd("r1", 7), stray)

        async def ask_active() -> None:
            replies = await bus.query(bus.keys.runs_active("*"), timeout_s=5.0)
            active.extend(decode(r.payload, [RunStarted]) for r in replies if r.ok)

        req = request("r1")
        started, seen, truth, ended = await play(bus, req, [0, 1, 2, 3], on_obs)
        for t in tokens:
            t.close()
    assert started.request == req
    assert [r.robot for r in started.robots] == [0, 1, 2, 3]
    assert ended.reason == "timeout"
    assert ended.k == 8  # 4 s of 0.5 s cycles
    assert ended.dropped == []
    for r in range(4):
        assert seen[r] == list(range(8)), seen[r]  # every cycle once, in order (none after end)
    frames = [t for t in truth if isinstance(t, TruthFrame)]
    assert [f.k for f in frames] == list(range(9))
    # The commands were applied: robot 0 moved at 0.1 m/s (clipped 0.15) from its start.
    first, last = frames[0].robots[0], frames[-1].robots[0]
    assert abs(first.x - last.x) + abs(first.y - last.y) > 0.3
    assert [a.run for a in active] == ["r1"]
    sim.wait_log("rejected", reason="bad_bytes")
    sim.wait_log("rejected", reason="not_in_run")
    assert sim.terminate() == 0


async def test_missing_and_vanishing_robots_are_dropped_and_the_run_goes_on(
    router: Router, spawn: Callable[..., ServiceProcess]
) -> None:
    start_sim(spawn, router)
    async with Bus(bus_settings(router.endpoint)) as bus:
        tokens = {i: bus.token(bus.keys.alive("robot", str(i))) for i in range(3)}  # no robot 3

        def on_obs(o: Observation) -> None:
            if o.k == 3 and o.robot == 2 and 2 in tokens:
                tokens.pop(2).close()  # robot 2's agent dies mid-run

        _, seen, truth, ended = await play(bus, request("r2", time_limit_s=5.0), [0, 1, 2], on_obs)
        for t in tokens.values():
            t.close()
    drops = [t for t in truth if isinstance(t, RobotDropped)]
    assert [(d.robot, d.k) for d in drops][:1] == [(3, 0)]
    assert {d.robot for d in drops} == {2, 3}
    assert ended.reason == "timeout"
    assert ended.dropped == [2, 3]
    assert seen[0] == list(range(10))
    assert 3 not in seen
    assert max(seen[2]) < 9  # no observations once dropped
    last = [t for t in truth if isinstance(t, TruthFrame)][-1]
    assert [r.robot for r in last.robots] == [0, 1]


async def test_two_runs_at_once_realtime_keeps_going_without_an_answer_and_abort(
    router: Router, spawn: Callable[..., ServiceProcess]
) -> None:
    sim = start_sim(spawn, router)
    async with Bus(bus_settings(router.endpoint)) as bus:
        tokens = [bus.token(bus.keys.alive("robot", str(i))) for i in range(4)]
        silent = 3  # answers nothing: real time goes on with its last (no) command

        def on_obs(o: Observation) -> None:
            if o.robot == silent:
                raise _Skip

        realtime = request("rt", clock="realtime", time_limit_s=3.0)
        long_run = request("long", time_limit_s=600.0)
        async with bus.subscribe(bus.keys.run_end("long")) as long_end:
            accepted = await start(bus, long_run)
            assert isinstance(accepted, RunAccepted)
            again = await start(bus, long_run)
            assert isinstance(again, ErrorReply)
            assert again.code == "run_exists"
            _, seen, truth, ended = await play(bus, realtime, [0, 1, 2, 3], on_obs)
            # The lock-step run "long" has waited for its robots all along; abort it.
            replies = await bus.query(
                bus.keys.run_abort("long"),
                payload=AbortRun(run="long", reason="test over"),
                timeout_s=5.0,
            )
            aborted = decode(replies[0].payload, [RunEnded])
            published = decode((await long_end.get(timeout_s=10.0)).payload, [RunEnded])
        for t in tokens:
            t.close()
    assert ended.reason == "timeout"
    assert ended.k == 6
    assert ended.dropped == []  # silence is no reason to drop a robot in real time
    assert seen[silent] == list(range(6))
    assert [f.k for f in truth if isinstance(f, TruthFrame)] == list(range(7))
    assert aborted.reason == "aborted"
    assert aborted.detail == "test over"
    assert published == aborted
    assert sim.terminate() == 0


async def test_a_host_batch_may_carry_only_its_own_robots(
    router: Router, spawn: Callable[..., ServiceProcess]
) -> None:
    """Issue 24: with --fleet (a secured deployment's layout), host h's command batch asking
    robot 2 (another host's) to be done is refused; the run goes on with every robot."""
    from protocol.batch import CommandBatch

    sim = start_sim(spawn, router, "--fleet", "h0=0,1", "--fleet", "h1=2,3")
    async with Bus(bus_settings(router.endpoint)) as bus:
        tokens = [bus.token(bus.keys.alive("robot", str(i))) for i in range(4)]

        def on_obs(o: Observation) -> None:
            if o.k == 1 and o.robot == 0:
                asyncio.get_running_loop().create_task(forge())

        async def forge() -> None:
            done = Command(run="rf", robot=2, k=1, v_m_s=0.0, omega_rad_s=0.0, done=True)
            batch = CommandBatch(run="rf", k=1, commands=[done])
            for _ in range(500):  # a flood: refused alike, logged once per interval
                await bus.publish(bus.keys.host_cmd("rf", "h0"), batch)

        _, seen, _, ended = await play(bus, request("rf"), [0, 1, 2, 3], on_obs)
        for t in tokens:
            t.close()
    assert ended.reason == "timeout"
    assert ended.dropped == []
    assert seen[2] == list(range(8))  # robot 2 was not ended by the forged "done"
    sim.wait_log("rejected", reason="foreign_robot")
    assert sim.terminate() == 0
    lines = [r for r in sim.lines if r.get("reason") == "foreign_robot"]
    assert len(lines) == 1  # 500 refusals, one line (services/runtime/throttle.py)
