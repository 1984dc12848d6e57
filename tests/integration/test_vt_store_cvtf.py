"""cVTF in lock-step over Zenoh gives the same run with one, two or three VT store replicas, and
when a replica is killed during the run: the snapshot rule makes the answer independent of which
replica serves a read, and acknowledged writes survive on the others."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from pathlib import Path

import pytest
from agent_runs import behaviour_key, inproc, record_key, robots_alive
from conftest import Router, ServiceProcess, bus_settings
from test_robot_agent_world_sim import run_over_bus

from protocol import ProtocolError, decode
from protocol.messages import RunRequest
from protocol.vt import VtStats
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]


@pytest.mark.parametrize(("n_replicas", "kill"), [(1, False), (2, False), (3, False), (3, True)])
async def test_cvtf_run_is_the_same_whatever_the_replicas(
    spawn: Callable[..., ServiceProcess],
    router: Router,
    tmp_path: Path,
    n_replicas: int,
    kill: bool,
) -> None:
    replicas = {
        f"r{i}": spawn(
            "services.vt_store",
            "--replica-id",
            f"r{i}",
            "--connect",
            router.endpoint,
            "--data",
            str(tmp_path / f"r{i}.sqlite"),
            "--digest-interval-s",
            "0.1",
            name=f"vt_store r{i}",
        )
        for i in range(n_replicas)
    }
    spawn("services.world_sim", "--connect", router.endpoint, "--id", "simw", name="world_sim")
    spawn("services.robot_agent", "--robots", "0-3", "--connect", router.endpoint, "--id", "ra")
    request = RunRequest(
        run=f"cv{n_replicas}{'k' if kill else ''}", field="M", method="cvtf+", seed=3
    )
    ref_records, ref_behaviours = inproc(request)
    assert any(r.stored for r in ref_records)  # the shared database is used

    async with Bus(bus_settings(router.endpoint)) as bus:
        await robots_alive(bus, 4)
        killed = asyncio.Event()

        async def kill_when_used() -> None:
            # Kill r0 once it holds a VT (of this run: the replicas are fresh), mid-run, mid-use.
            # Asked of r0 itself: a query is reliable; its digests are best effort, and once
            # under load none came in time.
            while True:
                for r in await bus.query(bus.keys.vt_stats("*", "r0"), timeout_s=1.0):
                    with contextlib.suppress(ProtocolError):
                        if r.ok and decode(r.payload, [VtStats]).size >= 1:
                            replicas["r0"].proc.kill()
                            killed.set()
                            return
                await asyncio.sleep(0.05)

        async with asyncio.TaskGroup() as tg:
            killer = tg.create_task(kill_when_used()) if kill else None
            ended, records, behaviours, _ = await run_over_bus(
                bus, request, (len(ref_records), len(ref_behaviours))
            )
            if killer is not None:
                assert killed.is_set(), "the run ended before r0 held a VT"
    assert ended.reason == "all_home"
    assert sorted(records, key=record_key) == sorted(ref_records, key=record_key)
    assert sorted(behaviours, key=behaviour_key) == sorted(ref_behaviours, key=behaviour_key)


async def test_a_repeated_run_starts_from_an_empty_shared_database(
    spawn: Callable[..., ServiceProcess], router: Router, tmp_path: Path
) -> None:
    # Replicas persist their databases; a run repeated under the same name (cpt campaign twice
    # with the same seeds) must not learn from the last one's trails (design §5: empty databases).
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
    spawn("services.world_sim", "--connect", router.endpoint, "--id", "simw", name="world_sim")
    spawn("services.robot_agent", "--robots", "0-3", "--connect", router.endpoint, "--id", "ra")
    request = RunRequest(run="again", field="M", method="cvtf+", seed=3)
    ref_records, ref_behaviours = inproc(request)
    assert any(r.stored for r in ref_records)
    async with Bus(bus_settings(router.endpoint)) as bus:
        await robots_alive(bus, 4)
        for _ in range(2):
            ended, records, _, _ = await run_over_bus(
                bus, request, (len(ref_records), len(ref_behaviours))
            )
            assert ended.reason == "all_home"
            assert sorted(records, key=record_key) == sorted(ref_records, key=record_key)
