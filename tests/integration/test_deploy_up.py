"""``cpt up`` as a real process: the default deployment starts, is visible, heals, and stops."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess, bus_settings, free_port

from deploy.deployment import load
from services.runtime import Bus

pytestmark = pytest.mark.integration

Spawn = Callable[..., ServiceProcess]


def _children_titles(parent: int) -> list[str]:
    """The command lines of ``parent``'s children."""
    out = []
    for proc in Path("/proc").iterdir():
        try:
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid == parent:
                out.append((proc / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except (OSError, ValueError):
            continue
    return out


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


async def test_default_deployment_starts_heals_and_stops_cleanly(
    spawn: Spawn, tmp_path: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    up = spawn(
        "deploy",
        "up",
        "--router",
        endpoint,
        "--log-dir",
        str(tmp_path / "logs"),
        "--viewer-http",
        "127.0.0.1:0",
        wait_alive=False,
        cwd=tmp_path,
        name="cpt up",
    )
    up.wait_log("ready", timeout_s=120)
    expected = {(i.service, i.instance) for i in load().instances()}
    assert ("router", "0") in expected
    assert len(expected) >= 2  # the router and at least one service

    async with Bus(bus_settings(endpoint)) as bus, bus.membership() as view:
        # a session just opened learns the router's declarations within milliseconds
        for service, instance in expected:
            await view.wait_alive(bus.keys.alive(service, instance), timeout_s=10)

    # cpt status lists them over the bus
    code, out, err = await _cpt("status", "--connect", endpoint)
    assert code == 0, err
    for service, instance in expected:
        line = next(ln for ln in out.splitlines() if ln.split()[:1] == [service])
        assert instance in line.split()

    # a crashed child is restarted and comes back alive
    victim = next((s, i) for s, i in sorted(expected) if s != "router")
    label = f"{victim[0]}/{victim[1]}"
    pid = int(str(up.wait_log("child alive", child=label)["pid"]))
    os.kill(pid, signal.SIGKILL)
    up.wait_log("child exited", child=label, timeout_s=30)
    again = up.wait_log("child alive", child=label, count=2, timeout_s=60)
    assert again["pid"] != pid

    started = [rec for rec in up.lines if rec.get("msg") == "child started"]
    # Every service, the router and the restarted one too, forked from the fork server
    # (deploy/forkserver.py) with its command line as its title.
    assert {rec["how"] for rec in started} == {"forked"}, started
    assert started[0]["child"] == "router/0", started  # asked first, before the session
    title = await asyncio.to_thread(Path(f"/proc/{again['pid']}/cmdline").read_bytes)
    assert f"-m services.{victim[0]} --id {victim[1]}".encode() in title
    # The fork server itself was forked by cpt up (not started by exec: deploy/forkserver.py,
    # fork_server), titled as the command it stands for: the router's module first, then the
    # world's.
    (server,) = [t for t in _children_titles(up.proc.pid) if " -m deploy.forkserver " in t]
    modules = server.split(" -m deploy.forkserver ")[1].split()
    assert modules[:2] == ["services.runtime.router", "services.world_sim"], modules
    pids = [int(str(rec["pid"])) for rec in started]
    up.proc.send_signal(signal.SIGTERM)
    assert up.proc.wait(timeout=60) == 0
    stopped = [rec for rec in up.lines if rec.get("msg") == "child stopped"]
    assert {str(rec["child"]) for rec in stopped} == {f"{s}/{i}" for s, i in expected}
    assert all(rec["code"] == 0 for rec in stopped), stopped
    assert stopped[-1]["child"] == "router/0"  # the router goes last
    assert all(_gone(p) for p in pids)
    assert "fork server" not in (tmp_path / "logs" / "forkserver.log").read_text()
    assert (tmp_path / "logs" / "router-0.log").exists()


async def test_subset_joins_an_existing_router(
    router: Router, spawn: Spawn, tmp_path: Path
) -> None:
    up = spawn(
        "deploy",
        "up",
        "--only",
        "vt_store",
        "--count",
        "vt_store=1",
        "--connect",
        router.endpoint,
        "--log-dir",
        str(tmp_path / "logs"),
        wait_alive=False,
        cwd=tmp_path,
        name="cpt up --only",
    )
    up.wait_log("ready", timeout_s=120)
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus, bus.membership() as view:
        await view.wait_alive(bus.keys.alive("vt_store", "vt0"), timeout_s=10)
        await view.wait_alive(bus.keys.alive("router", f"test{router.port}"), timeout_s=10)
        assert [k for k in view.alive if "/alive/router/" in k] == [
            bus.keys.alive("router", f"test{router.port}")
        ]
    up.proc.send_signal(signal.SIGINT)
    assert up.proc.wait(timeout=60) == 0


async def test_status_without_a_router_says_so() -> None:
    code, _, err = await _cpt("status", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert code == 1
    assert "is a router running" in err


async def _cpt(*args: str) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "deploy",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    async with asyncio.timeout(60):
        out, err = await proc.communicate()
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()
