"""One identity per robot-agent process (issue 24): with one agent's credentials, forging another
agent's robots' commands or events, speaking for its host, declaring its robots' tokens, hearing
where the source is (the run's announcement), or freezing a VT database is refused, against a
real secured router (and a replica). Each refusal has a control: the same thing on the agent's
own robots (or for another role) gets through, so a refusal cannot be an empty system."""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import ServiceProcess, free_port

from deploy.security.init import init, parse_hosts
from protocol import ErrorReply, decode, encode
from protocol.vt import VtWrite
from services.runtime import Bus, SessionSettings
from services.runtime.credentials import session_fields

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

Spawn = Callable[..., ServiceProcess]
FLEET = {"robots0-1": (0, 1), "robots2-3": (2, 3)}
WAIT_S = 1.5


def _as(secure: Path, role: str, **change: object) -> SessionSettings:
    fields = session_fields(secure, role, None) | change
    return SessionSettings.model_validate(fields)


async def _delivered(sender: Bus, watcher: Bus, pattern: str, key: str) -> bool:
    """Does a publication by ``sender`` on ``key`` reach ``watcher``'s subscriber?"""
    async with watcher.subscribe(pattern) as sub:
        await asyncio.sleep(0.3)  # the subscription reaches the router
        await sender.publish(key, b"probe " + key.encode())
        try:
            while True:
                sample = await sub.get(timeout_s=WAIT_S)
                if sample.key == key:
                    return True
        except TimeoutError:
            return False


async def test_one_agent_cannot_speak_for_another(spawn: Spawn, tmp_path: Path) -> None:
    port = free_port()
    secure = tmp_path / "secure"
    secure.mkdir()
    layout = init(
        secure, parse_hosts(["localhost=127.0.0.1"]), router=f"tls/127.0.0.1:{port}", fleet=FLEET
    )
    assert layout == FLEET
    up = spawn(
        "deploy", "up", "-f", str(secure / "deployment.toml"), "--only", "router,vt_store",
        "--count", "vt_store=1", "--log-dir", str(tmp_path / "logs"),
        wait_alive=False, cwd=tmp_path, name="cpt up",
    )  # fmt: skip
    up.wait_log("ready", timeout_s=120)
    host_cert = {
        "tls": {
            **session_fields(secure, "agent-robots0-1", None)["tls"],
            "connect_certificate": str(secure / "certs" / "localhost.pem"),
            "connect_private_key": str(secure / "certs" / "localhost.key"),
        }
    }
    async with (
        Bus(_as(secure, "agent-robots0-1")) as a,
        Bus(_as(secure, "agent-robots0-1", **host_cert)) as a_without_its_cert,
        Bus(_as(secure, "world")) as world,
        Bus(_as(secure, "observer")) as obs,
    ):
        k = a.keys
        # Commands: its own robots' reach the world, another agent's robots' do not.
        assert await _delivered(a, world, k.cmd("run1", "*"), k.cmd("run1", 0))
        assert not await _delivered(a, world, k.cmd("run1", "*"), k.cmd("run1", 2))
        assert await _delivered(a, world, k.host_cmd("run1", "*"), k.host_cmd("run1", "robots0-1"))
        assert not await _delivered(
            a, world, k.host_cmd("run1", "*"), k.host_cmd("run1", "robots2-3")
        )
        # Events (the results the tracker records).
        assert await _delivered(a, obs, k.event("run1", "*"), k.event("run1", 1))
        assert not await _delivered(a, obs, k.event("run1", "*"), k.event("run1", 3))
        # The run's announcement (the source in it) reaches observers, not agents; its briefing
        # (the same without the source) reaches agents.
        announce, brief = k.run_announce("run1"), k.run_brief("run1")
        assert await _delivered(world, obs, announce, announce)
        assert not await _delivered(world, a, announce, announce)
        assert await _delivered(world, a, brief, brief)
        # The agent's password with a certificate that is not its own gets none of its rights.
        assert not await _delivered(a_without_its_cert, world, k.cmd("run1", "*"), k.cmd("run1", 0))
        # Liveliness tokens: its own robots' only.
        with a.token(k.alive("robot", 0)), a.token(k.alive("robot", 2)):
            await asyncio.sleep(0.5)
            seen = await obs.alive(k.alive_all("robot"), timeout_s=WAIT_S)
        assert k.alive("robot", 0) in seen
        assert k.alive("robot", 2) not in seen
        # Freezing a database: the write reaches the replica, which refuses it.
        freeze = VtWrite.model_validate(
            {
                "db": "run1",
                "k": 0,
                "actor": "evil",
                "seq": 1,
                "inserts": [
                    {"order": 2**62 - i, "origin": "e", "sx": 1, "sy": 1, "ex": 1, "ey": 1, "q0": 1}
                    for i in range(64)
                ],
            }
        )
        replies = await a.query(k.vt_write("run1"), payload=encode(freeze), timeout_s=5)
        assert replies
        assert all(decode(r.payload, [ErrorReply]).code == "out_of_window" for r in replies)
    up.proc.send_signal(signal.SIGTERM)
    assert up.proc.wait(timeout=60) == 0
