"""One worker's runs over the bus, each started once the world has ended the one before
(``BusRunner.run_stream``): real processes, the tracker held back to make the overlap certain."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
from bus_campaigns import start_services
from conftest import Router, ServiceProcess

from protocol.messages import RunRequest
from services.experiments import inproc
from services.experiments.bus_runner import BusRunner
from services.experiments.campaign import RunControlError
from services.runtime import SessionSettings
from services.tracker.records import RunResult

pytestmark = pytest.mark.integration
Spawn = Callable[..., ServiceProcess]


def _request(name: str, seed: int, **world: object) -> RunRequest:
    return RunRequest(run=name, field="M", method="bus", seed=seed, time_limit_s=30.0, world=world)


def _same(r: RunResult) -> tuple[object, ...]:
    """What the wirings must agree on (the database's name and the wall time aside)."""
    return (r.request, r.trackouts, r.events, r.trajectory, r.collisions, r.ended, r.dropped)


def _tracker(spawn: Spawn, router: Router, tmp: Path) -> ServiceProcess:
    bus = ["--mode", "client", "--connect", router.endpoint]
    db = str(tmp / "tracker.sqlite")
    return spawn("services.tracker", *bus, "--id", "t0", "--db", db, "--grace-s", "10")


def test_the_next_run_starts_before_the_last_ones_record_and_results_keep_order(
    router: Router, spawn: Spawn, tmp_path: Path
) -> None:
    (world,) = start_services(spawn, router, tmp_path, tracker=False)
    tracker = _tracker(spawn, router, tmp_path)
    requests = [_request(f"stream-{i}", seed=i) for i in range(3)]
    settings = SessionSettings(mode="client", connect=(router.endpoint,), listen=())
    with BusRunner(settings) as runner:
        runner.wait_routes()
        os.kill(tracker.proc.pid, signal.SIGSTOP)  # no record can be assembled meanwhile
        results: list[RunResult] = []
        done = threading.Thread(target=lambda: results.extend(runner.run_stream(requests)))
        try:
            done.start()
            # The second run starts while the first one's record cannot exist yet.
            world.wait_log("run accepted", run="stream-1", timeout_s=60)
            assert results == []
        finally:
            os.kill(tracker.proc.pid, signal.SIGCONT)
        done.join(timeout=120)
        assert not done.is_alive()
    assert [r.run for r in results] == [r.run for r in requests]
    assert [_same(r) for r in results] == [_same(inproc.run(r)) for r in requests]


def test_a_run_refused_at_its_start_stops_the_stream_before_the_next(
    router: Router, spawn: Spawn, tmp_path: Path
) -> None:
    (world,) = start_services(spawn, router, tmp_path)
    settings = SessionSettings(mode="client", connect=(router.endpoint,), listen=())
    with BusRunner(settings) as runner:
        runner.wait_routes()
        stream = runner.run_stream([_request("first", 0, no_such_setting=1), _request("second", 1)])
        with pytest.raises(RunControlError, match="refused"):
            list(stream)
    assert not any(rec.get("run") == "second" for rec in world.lines)
