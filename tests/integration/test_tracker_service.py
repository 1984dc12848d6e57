"""The tracker service over real Zenoh: a run streamed on the bus comes back whole, survives restarts."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import Router, ServiceProcess, bus_settings

from protocol.batch import TruthBatch
from protocol.codec import encode, unpack
from protocol.messages import RobotTruth, RunRequest, TruthFrame
from services.experiments import inproc
from services.runtime import Bus
from services.tracker.records import RunResult

pytestmark = pytest.mark.integration

TIMEOUT_S = 10.0


def _frames(res: RunResult) -> list[TruthFrame]:
    """Truth frames carrying the run's (decimated) robot paths."""
    out = []
    for i, k in enumerate(res.trajectory.k):
        robots = [
            RobotTruth(
                robot=r,
                x=pts[i][0],
                y=pts[i][1],
                theta=0.0,
                conc=0.0,
                gas=0.0,
                wind_u=0.0,
                wind_v=0.0,
            )
            for r, pts in res.trajectory.xy.items()
        ]
        out.append(
            TruthFrame(
                run=res.run,
                k=k,
                t_s=k * 0.5,
                robots=robots,
                collisions=[c for kc, c in res.collisions if kc == k],
            )
        )
    return out


async def _ask(bus: Bus, key: str) -> dict[str, Any]:
    replies = await bus.query(key, timeout_s=TIMEOUT_S)
    ok = [r for r in replies if r.ok]
    assert ok, f"no answer to {key}: {replies}"
    data: dict[str, Any] = unpack(ok[0].payload)
    return data


async def _until(bus: Bus, cond: Callable[[dict[str, Any]], bool], key: str) -> dict[str, Any]:
    """Ask again until the answer satisfies ``cond`` (each ask is a bounded wait)."""
    async with asyncio.timeout(TIMEOUT_S):
        while True:
            data = await _ask(bus, key)
            if cond(data):
                return data
            await asyncio.sleep(0.05)


async def _stream(bus: Bus, res: RunResult, frames: list[TruthFrame]) -> None:
    k = bus.keys
    for f in frames:
        await bus.publish(k.truth(res.run), f)
    for rec in [*res.trackouts, *res.events]:
        await bus.publish(k.event(res.run, rec.robot), rec)


async def _wait_ready(bus: Bus, run: str) -> None:
    """The tracker's subscriptions and queryable have reached this session (through the router)."""
    await bus.wait_subscribers(bus.keys.run_end(run), timeout_s=TIMEOUT_S)
    await bus.wait_queryables(bus.keys.tracker_runs(run), timeout_s=TIMEOUT_S)


def _tracker(spawn: Callable[..., ServiceProcess], router: Router, db: Path) -> ServiceProcess:
    return spawn(
        "services.tracker",
        "--mode",
        "client",
        "--connect",
        router.endpoint,
        "--db",
        str(db),
        "--grace-s",
        "0.2",
        "--id",
        "t0",
    )


async def test_streamed_run_is_stored_whole_and_survives_restarts(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    res = inproc.run(RunRequest(run="svc-a", field="S", method="cvtf", seed=4, time_limit_s=60.0))
    assert res.trackouts, "the run should have Track-Outs to check"
    db = tmp_path / "tracker.sqlite"
    tracker = _tracker(spawn, router, db)
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
        k = bus.keys
        await _wait_ready(bus, res.run)
        await bus.publish(k.run_announce(res.run), res.started)
        frames = _frames(res)
        half = len(frames) // 2
        await _stream(bus, res, frames[:half])
        await _until(
            bus, lambda d: d["runs"] and d["runs"][0]["truth"] == half, k.tracker_runs(res.run)
        )

        # a restart in the middle of the run loses nothing already received
        assert tracker.terminate() == 0
        tracker = _tracker(spawn, router, db)
        await _wait_ready(bus, res.run)
        listed = await _ask(bus, bus.keys.tracker_runs(res.run))
        assert listed["runs"][0]["status"] == "running"
        assert listed["runs"][0]["truth"] == half

        async with bus.subscribe(k.tracker_ended(res.run)) as ended:
            for f in frames[half:]:
                await bus.publish(k.truth(res.run), f)
            for rec in [*res.trackouts, *res.events]:
                await bus.publish(k.event(res.run, rec.robot), rec)
            await _until(
                bus, lambda d: d["runs"][0]["truth"] == len(frames), k.tracker_runs(res.run)
            )
            await bus.publish(k.run_end(res.run), res.ended)
            notice = unpack((await ended.get(timeout_s=TIMEOUT_S)).payload)
        assert notice == {"run": res.run, "status": "ended"}

        got = RunResult.from_json((await _ask(bus, bus.keys.tracker_run(res.run)))["result"])
        assert got.trackouts == res.trackouts
        assert got.events == res.events
        assert got.trajectory == res.trajectory
        assert got.collisions == res.collisions
        assert got.metrics() == res.metrics()

        # and after a restart once the run has ended
        assert tracker.terminate() == 0
        tracker = _tracker(spawn, router, db)
        await _wait_ready(bus, res.run)
        cell = (await _ask(bus, bus.keys.tracker_metrics(res.run)))["cell"]
        m = res.metrics()
        assert (cell["trackouts"], cell["successes"], cell["cys_mean"]) == (
            m.trackouts,
            m.successes,
            m.cys,
        )
        summary = await _ask(bus, bus.keys.tracker_summary("svc"))
        assert [c["method"] for c in summary["cells"]] == ["cvtf"]


async def test_bad_queries_get_error_replies_and_the_service_keeps_running(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    _tracker(spawn, router, tmp_path / "t.sqlite")
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
        await bus.wait_queryables(bus.keys.tracker_runs(), timeout_s=TIMEOUT_S)
        replies = await bus.query(f"{bus.keys.base}/tracker/nonsense", timeout_s=TIMEOUT_S)
        assert len(replies) == 1
        assert not replies[0].ok
        assert b"unknown tracker topic" in replies[0].payload
        await bus.publish(bus.keys.truth("x"), b"\x00garbage")
        unknown = await _ask(bus, bus.keys.tracker_run("never-ran"))
        assert unknown == {"run": "never-ran", "status": "unknown"}


async def test_a_record_on_another_robots_key_is_refused(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    """Issue 24: forged successful Track-Outs for robot 2 sent on robot 0's key (all a robot's
    credentials let it publish) do not enter robot 2's results; the tracker logs them."""
    res = inproc.run(RunRequest(run="svc-f", field="S", method="cvtf", seed=4, time_limit_s=60.0))
    assert res.trackouts
    tracker = _tracker(spawn, router, tmp_path / "tracker.sqlite")
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
        k = bus.keys
        await _wait_ready(bus, res.run)
        await bus.publish(k.run_announce(res.run), res.started)
        forged = [
            t.model_copy(update={"robot": 2, "outcome": "success", "k_end": t.k_end + 1000 + i})
            for i, t in enumerate(res.trackouts * 8)
        ]
        for rec in forged:
            await bus.publish(k.event(res.run, 0), rec)  # on robot 0's key: not robot 2's
        await _stream(bus, res, _frames(res))
        await bus.publish(k.run_end(res.run), res.ended)
        got = await _until(bus, lambda d: "result" in d, k.tracker_run(res.run))
        result = RunResult.from_json(got["result"])
        assert result.trackouts == res.trackouts
        assert result.metrics() == res.metrics()
    rejected = tracker.wait_log("rejected", reason="wrong_channel")
    assert rejected["count"] >= 1


async def test_a_run_streamed_in_truth_batches_is_stored_whole(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    """A lock-step simulator sends its frames in TruthBatches (docs/contracts.md): the run comes
    back the same as frame by frame; a frame of another run inside a batch is refused."""
    res = inproc.run(RunRequest(run="svc-b", field="S", method="cvtf", seed=4, time_limit_s=60.0))
    tracker = _tracker(spawn, router, tmp_path / "tracker.sqlite")
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
        k = bus.keys
        await _wait_ready(bus, res.run)
        await bus.publish(k.run_announce(res.run), res.started)
        frames = [encode(f) for f in _frames(res)]
        alien = encode(TruthFrame(run="svc-other", k=3, t_s=1.5, robots=[]))
        await bus.publish(k.truth(res.run), TruthBatch(run=res.run, frames=[alien]))
        for i in range(0, len(frames), 7):  # batches of 7, the last one shorter
            await bus.publish(k.truth(res.run), TruthBatch(run=res.run, frames=frames[i : i + 7]))
        await _stream(bus, res, [])
        await bus.publish(k.run_end(res.run), res.ended)
        got = await _until(bus, lambda d: "result" in d, k.tracker_run(res.run))
        result = RunResult.from_json(got["result"])
        assert result.trajectory == res.trajectory
        assert result.collisions == res.collisions
        assert result.metrics() == res.metrics()
        listed = await _ask(bus, k.tracker_runs("svc-other"))
        assert listed["runs"] == []  # the alien frame opened no run of its own
    rejected = tracker.wait_log("rejected", reason="wrong_channel")
    assert "svc-other" in rejected["detail"]
