"""``cpt store ...`` against a real replica: the JSON it prints is the maps a plain get receives."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import msgpack
import pytest
from conftest import REPO, Router, ServiceProcess, bus_settings

from services.runtime import Bus
from services.vt_store import Insert, WriteBatch, vt_id
from services.vt_store.bus_client import BusStore

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.vt_store.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_store_commands_print_the_replicas_maps(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    for rid in ("a", "b"):
        spawn(
            "services.vt_store",
            "--replica-id",
            rid,
            "--connect",
            router.endpoint,
            "--data",
            str(tmp_path / f"{rid}.sqlite"),
        )

    async def write_and_get() -> list[dict[str, object]]:
        async with Bus(bus_settings(router.endpoint)) as bus, BusStore(bus) as store:
            await store.wait_replicas(2)
            vid = vt_id(0, 0, "r0")
            await store.write(
                "run9", WriteBatch(k=0, actor="r0", inserts=[Insert(vid, 1, 2, 1.5, 2, 3.0)])
            )
            replies = await bus.query(bus.keys.vt_stats(), timeout_s=5)
            return sorted(
                (msgpack.unpackb(r.payload) for r in replies if r.ok), key=lambda m: m["replica"]
            )

    plain = asyncio.run(write_and_get())
    out = _cli("stats", "--json", "--connect", router.endpoint)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == plain

    out = _cli("ls", "--json", "--connect", router.endpoint)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == [
        {"db": "run9", "replicas": ["a", "b"], "size": 1, "agree": True}
    ]

    out = _cli("near", "run9", "1.1", "2", "0.2", "--json", "--connect", router.endpoint)
    assert out.returncode == 0, out.stderr
    (vt,) = json.loads(out.stdout)["vts"]
    assert (vt["order"], vt["origin"], vt["q"]) == (0, "r0", 3.0)

    out = _cli("dump", "run9", "--replica", "b", "--json", "--connect", router.endpoint)
    assert out.returncode == 0, out.stderr
    assert [v["q"] for v in json.loads(out.stdout)["vts"]] == [3.0]

    out = _cli("dump", "nothing", "--connect", router.endpoint)
    assert out.returncode == 1
    assert "unknown_db" in out.stderr


def test_store_command_without_replicas_says_how_to_start_one(router: Router) -> None:
    out = _cli("stats", "--connect", router.endpoint, "--timeout-s", "1")
    assert out.returncode == 1
    assert "python -m services.vt_store --replica-id" in out.stderr
