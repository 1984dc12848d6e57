"""Real processes: a router, echo services, liveliness after a kill, SIGTERM exit codes."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess, bus_settings, free_port

from protocol import ErrorReply, decode, encode
from services.runtime import Bus
from services.runtime.echo import echo_keys

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "protocol"))
from golden_examples import examples

pytestmark = pytest.mark.integration

Spawn = Callable[..., ServiceProcess]


async def _exchange_every_kind(bus: Bus, instance: str) -> None:
    key_in, key_out, _ = echo_keys(bus.keys, instance)
    async with bus.subscribe(key_out, policy="block") as out:
        await bus.wait_subscribers(key_in, timeout_s=10)
        for kind, message in examples().items():
            await bus.publish(key_in, message)
            echoed = await out.get(10)
            # decoded and re-encoded by another process: identical bytes, equal message
            assert echoed.payload == encode(message), kind
            assert decode(echoed.payload) == message
        await bus.publish(key_in, b"\xc1 not msgpack")
        refusal = decode((await out.get(10)).payload, expect=[ErrorReply])
        assert refusal.code == "bad_bytes"


async def test_every_kind_through_a_router_between_client_processes(
    router: Router, spawn: Spawn
) -> None:
    spawn(
        "services.runtime.echo",
        "--mode",
        "client",
        "--connect",
        router.endpoint,
        "--listen",
        "none",
        "--id",
        "e1",
    )
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
        await _exchange_every_kind(bus, "e1")


async def test_every_kind_peer_to_peer_without_a_router(spawn: Spawn) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spawn(
        "services.runtime.echo",
        "--mode",
        "peer",
        "--listen",
        endpoint,
        "--connect",
        "none",
        "--id",
        "p1",
    )
    async with Bus(bus_settings(endpoint)) as bus:
        await _exchange_every_kind(bus, "p1")


async def test_query_reaches_queryables_in_several_processes(router: Router, spawn: Spawn) -> None:
    for i in range(3):
        spawn("services.runtime.echo", "--connect", router.endpoint, "--id", f"q{i}")
    async with Bus(bus_settings(router.endpoint)) as bus:
        for i in range(3):
            await bus.wait_queryables(echo_keys(bus.keys, f"q{i}")[2], timeout_s=10)
        replies = await bus.query(echo_keys(bus.keys, "*")[2], payload=b"hi", timeout_s=5)
        assert sorted((r.ok, r.key, r.payload) for r in replies) == [
            (True, echo_keys(bus.keys, f"q{i}")[2], b"hi") for i in range(3)
        ]
        failed = await bus.query(echo_keys(bus.keys, "*")[2], parameters={"fail": 1}, timeout_s=5)
        assert len(failed) == 3
        assert {decode(r.payload, expect=[ErrorReply]).code for r in failed} == {"asked_to_fail"}


async def test_killed_process_leaves_the_membership_view_within_a_second(
    router: Router, spawn: Spawn
) -> None:
    victim = spawn("services.runtime.echo", "--connect", router.endpoint, "--id", "victim")
    survivor = spawn("services.runtime.echo", "--connect", router.endpoint, "--id", "survivor")
    async with Bus(bus_settings(router.endpoint)) as bus, bus.membership() as view:
        victim_key = bus.keys.alive("echo", "victim")
        await view.wait_alive(victim_key, timeout_s=10)
        await view.wait_alive(bus.keys.alive("echo", "survivor"), timeout_s=10)
        await view.wait_alive(bus.keys.alive("router", f"test{router.port}"), timeout_s=10)
        victim.proc.send_signal(signal.SIGKILL)
        await view.wait_gone(victim_key, timeout_s=1.0)  # the bound
        assert bus.keys.alive("echo", "survivor") in view.alive
        assert victim.proc.wait(timeout=10) == -signal.SIGKILL
    assert survivor.proc.poll() is None


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_a_service_with_exit_0_within_its_bound(
    router: Router, spawn: Spawn, sig: signal.Signals
) -> None:
    shutdown_s = 2.0
    sp = spawn(
        "services.runtime.echo",
        "--connect",
        router.endpoint,
        "--id",
        "stopme",
        "--shutdown-s",
        str(shutdown_s),
    )
    sp.proc.send_signal(sig)
    # the bound: shutdown_s for the tasks plus the runner's 2 s margin for closing the session
    assert sp.proc.wait(timeout=shutdown_s + 2.0) == 0
    assert sp.wait_log("stopped")["exit_code"] == 0


def test_router_stops_cleanly_on_sigterm(router: Router) -> None:
    assert router.process.terminate(timeout_s=7.0) == 0


def test_bad_flags_fail_with_a_message(spawn: Spawn) -> None:
    sp = spawn("services.runtime.echo", "--id", "not/one/chunk", wait_alive=False)
    assert sp.proc.wait(timeout=30) != 0
    sp.close()  # its stderr read to the end
    assert "not a valid key chunk" in "\n".join(sp.raw), sp.stderr()
