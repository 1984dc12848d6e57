"""Issue 24's attacks beside a real run, in a secured deployment with two robot-agent processes:
with agent robots0-1's credentials an attacker forges Track-Outs of agent robots2-3's robots (on
their keys: the router refuses; on its own robots' keys: the tracker refuses), writes 64 inserts
at order 2**62 into the run's database and floods wrong-cycle commands. The run's result is the
one the same run gives in process (no result changed by another identity, no acknowledged write
lost: the cVTF run reads back what its robots wrote), and the replicas agree."""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import ServiceProcess, free_port

from deploy.security.init import init, parse_hosts
from protocol import decode, encode
from protocol.messages import Command, RunStarted, TrackOutRecord
from protocol.vt import VtStats, VtWrite
from services.runtime import Bus, SessionSettings
from services.runtime.credentials import session_fields

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

FLEET = {"robots0-1": (0, 1), "robots2-3": (2, 3)}
SAME = ("metrics", "ended", "trackouts", "events", "dropped", "collisions", "trajectory")


def _as(secure: Path, role: str) -> SessionSettings:
    return SessionSettings.model_validate(session_fields(secure, role, None))


def _forged(run: str, robot: int, i: int) -> TrackOutRecord:
    return TrackOutRecord(
        run=run, robot=robot, index=10_000 + i, method="cvtf", k_start=1, k_end=5,
        outcome="success", t_l=4, bias_rad=0.1, branch="greedy", start={"x": 1, "y": 1},
        end={"x": 2, "y": 2}, source_dist_start_m=3.0, source_dist_end_m=0.1, psi_l_rad=0.0,
    )  # fmt: skip


async def _attack(secure: Path, stop: asyncio.Event) -> dict[str, int]:
    sent = {"forged_other_key": 0, "forged_own_key": 0, "freeze": 0, "wrong_cycle": 0}
    async with Bus(_as(secure, "agent-robots0-1")) as a:
        k = a.keys
        async with a.subscribe(k.run_brief("*")) as ann:  # (the announce is closed to agents)
            started = decode((await ann.get(timeout_s=60)).payload, [RunStarted])
        run, db = started.run, started.vt_db
        assert db is not None
        freeze = VtWrite.model_validate(
            {"db": db, "k": 0, "actor": "evil", "seq": 1, "inserts": [
                {"order": 2**62 - i, "origin": "e", "sx": 1, "sy": 1, "ex": 1, "ey": 1, "q0": 9}
                for i in range(64)]}
        )  # fmt: skip
        i = 0
        while not stop.is_set():
            for robot in (2, 3):
                await a.publish(k.event(run, robot), _forged(run, robot, i))
                sent["forged_other_key"] += 1
                await a.publish(k.event(run, 0), _forged(run, robot, i))
                sent["forged_own_key"] += 1
            await a.publish(k.vt_ops(db, "evil"), encode(freeze))
            await a.query(k.vt_write(db), payload=encode(freeze), timeout_s=1)
            sent["freeze"] += 2
            for _ in range(20):
                bad = Command(run=run, robot=0, k=10_000_000, v_m_s=0.0, omega_rad_s=0.0)
                await a.publish(k.cmd(run, 0), bad)
                sent["wrong_cycle"] += 1
            i += 1
            await asyncio.sleep(0.05)
    return sent


async def test_attacks_beside_a_run_change_nothing(
    spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    port = free_port()
    secure = tmp_path / "secure"
    secure.mkdir()
    init(secure, parse_hosts(["localhost=127.0.0.1"]), router=f"tls/127.0.0.1:{port}", fleet=FLEET)
    up = spawn(
        "deploy", "up", "-f", str(secure / "deployment.toml"), "--log-dir", str(tmp_path / "logs"),
        "--viewer-http", "off", wait_alive=False, cwd=tmp_path, name="cpt up",
    )  # fmt: skip
    up.wait_log("ready", timeout_s=120)
    run_args = ["--field", "S", "--method", "cvtf", "--seed", "3", "--set", "time_limit_s=60"]
    stop = asyncio.Event()
    attack = asyncio.create_task(_attack(secure, stop))
    bus_run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "deploy", "run", *run_args, "--security", str(secure),
        "--role", "operator", "--out", str(tmp_path / "bus"), "--no-progress", cwd=tmp_path,
    )  # fmt: skip
    assert await asyncio.wait_for(bus_run.wait(), timeout=240) == 0
    stop.set()
    sent = await attack
    assert all(n > 0 for n in sent.values()), sent
    inproc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "deploy", "run", *run_args, "--transport", "inproc",
        "--out", str(tmp_path / "inproc"), "--no-progress", cwd=tmp_path,
    )  # fmt: skip
    assert await asyncio.wait_for(inproc.wait(), timeout=240) == 0
    got = json.loads((tmp_path / "bus" / "run.json").read_text())
    want = json.loads((tmp_path / "inproc" / "run.json").read_text())
    for field in SAME:
        assert got[field] == want[field], field
    async with Bus(_as(secure, "observer")) as obs:
        db = got["started"]["vt_db"]
        replies = await obs.query(obs.keys.vt_stats(db), timeout_s=5)
        stats = [decode(r.payload, [VtStats]) for r in replies if r.ok]
        assert len(stats) == 3
        assert len({s.digest for s in stats}) == 1  # the replicas agree
        assert all(s.size > 0 for s in stats)
    up.proc.send_signal(signal.SIGTERM)
    assert up.proc.wait(timeout=60) == 0
    # The attacks arrived and were refused where the checks are (not silently lost elsewhere).
    logs = tmp_path / "logs"
    assert '"wrong_channel"' in (logs / "tracker-0.log").read_text()
    assert '"wrong_cycle"' in (logs / "world_sim-sim0.log").read_text()
