"""Nothing listens that should not (issue 24): the listening TCP sockets of every process of a
default and of a secured ``cpt up``, read from /proc for the deployment's own pids."""

from __future__ import annotations

import ipaddress
import os
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess, bus_settings, free_port, listening_sockets

from deploy.security.init import init, parse_hosts
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

Spawn = Callable[..., ServiceProcess]


def _listeners(up: ServiceProcess) -> dict[str, set[tuple[str, int]]]:
    """label -> the sockets it listens on, for cpt up itself and every child it started."""
    out = {"cpt up": listening_sockets(up.proc.pid)}
    for rec in up.lines:
        if rec.get("msg") == "child alive":
            out[str(rec["child"])] = listening_sockets(int(str(rec["pid"])))
    return out


def _stop(up: ServiceProcess) -> None:
    up.proc.send_signal(signal.SIGTERM)
    assert up.proc.wait(timeout=60) == 0


def test_the_default_deployment_listens_on_loopback_only(spawn: Spawn, tmp_path: Path) -> None:
    port, http = free_port(), free_port()
    up = spawn(
        "deploy", "up", "--router", f"tcp/127.0.0.1:{port}", "--log-dir", str(tmp_path / "logs"),
        "--viewer-http", f"127.0.0.1:{http}", wait_alive=False, cwd=tmp_path, name="cpt up",
    )  # fmt: skip
    up.wait_log("ready", timeout_s=120)
    found = _listeners(up)
    assert len(found) >= 8  # cpt up, the router and every service
    every = {s for socks in found.values() for s in socks}
    assert every, found
    assert all(ipaddress.ip_address(a).is_loopback for a, _ in every), found
    assert ("127.0.0.1", port) in found["router/0"]
    assert ("127.0.0.1", http) in found["viewer/0"]
    _stop(up)


def test_a_secured_deployment_listens_on_its_router_and_viewer_only(
    spawn: Spawn, tmp_path: Path
) -> None:
    port, http = free_port(), free_port()
    secure = tmp_path / "secure"
    secure.mkdir()
    init(secure, parse_hosts(["localhost=127.0.0.1"]), router=f"tls/127.0.0.1:{port}")
    up = spawn(
        "deploy", "up", "-f", str(secure / "deployment.toml"), "--log-dir",
        str(tmp_path / "logs"), "--viewer-http", f"127.0.0.1:{http}",
        wait_alive=False, cwd=tmp_path, name="cpt up",
    )  # fmt: skip
    up.wait_log("ready", timeout_s=120)
    found = _listeners(up)
    assert len(found) >= 8
    listening = {label: socks for label, socks in found.items() if socks}
    assert listening == {
        "router/0": {("127.0.0.1", port)},
        "viewer/0": {("127.0.0.1", http)},
    }
    # Files it wrote are private: 0600 in 0700 folders.
    logs = tmp_path / "logs"
    assert logs.stat().st_mode & 0o777 == 0o700
    written = [f for f in logs.iterdir() if f.is_file()]
    written += [f for f in tmp_path.rglob("*.sqlite*") if f.is_file()]
    assert any(f.suffix == ".sqlite" for f in written), written
    for f in written:
        assert f.stat().st_mode & 0o777 == 0o600, f
        assert f.parent.stat().st_mode & 0o777 == 0o700, f.parent
    _stop(up)


async def test_a_peer_told_to_listen_nowhere_opens_no_listener(router: Router) -> None:
    before = listening_sockets(os.getpid())
    endpoint = router.endpoint
    async with Bus(bus_settings(endpoint, listen=())):
        assert listening_sockets(os.getpid()) == before
    async with Bus(bus_settings(endpoint, mode="client")):
        assert listening_sockets(os.getpid()) == before
    async with Bus(bus_settings(endpoint)):  # a peer by default: one loopback listener
        new = listening_sockets(os.getpid()) - before
        assert len(new) == 1
        assert all(ipaddress.ip_address(a).is_loopback for a, _ in new)
