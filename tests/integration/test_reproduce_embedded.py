"""The README's main job: ``cpt reproduce`` on the embedded local default, over the bus, and the
one deployment it keeps to its end.

No services are running, so the command starts the default deployment (``cpt up`` on a free
loopback port) for itself, runs every run through the world simulator, robot agents, VT store and
tracker processes, writes its report, and stops the deployment again.

The command decides its deployment once, before its first run. ``CPT_LOCAL_ROUTER`` names a free
port that stands for 7447 here (others' deployments may hold the real one): while the command
runs, a secured router (user/password) appears there. A command that looked again between its
campaign and its sweeps would meet it, be refused, and exit 2 without a report; this one
completes. With the secured router there from the start, the command refuses before any run.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import ServiceProcess, free_port, start_process

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(600)]


def _secured_router(
    spawn: Callable[..., ServiceProcess], tmp_path: Path, endpoint: str
) -> ServiceProcess:
    """Someone else's secured deployment's router: it refuses a session without credentials."""
    (tmp_path / "users.txt").write_text("other:s3cret\n")
    (tmp_path / "pw").write_text("s3cret\n")
    return spawn(
        "services.runtime.router",
        "--listen",
        endpoint,
        "--root",
        "other",
        "--id",
        "intruder",
        "--user",
        "other",
        "--password-file",
        str(tmp_path / "pw"),
        "--auth-dictionary",
        str(tmp_path / "users.txt"),
        name="secured router",
    )


def _reproduce(cwd: Path, local: str, *extra: str) -> ServiceProcess:
    return start_process(
        "services.experiments.cli",
        "reproduce",
        "--out",
        "out",
        "--runs",
        "1",
        "--sweep-runs",
        "1",
        "--workers",
        "2",
        "--set",
        "time_limit_s=30",
        "--no-progress",
        *extra,
        name="cpt reproduce",
        env={"CPT_LOCAL_ROUTER": local},
        cwd=cwd,
    )


def test_reproduce_keeps_its_embedded_deployment_when_another_appears_on_the_default(
    tmp_path: Path, spawn: Callable[..., ServiceProcess]
) -> None:
    local = f"tcp/127.0.0.1:{free_port()}"  # stands for 7447; nothing listens there yet
    cmd = _reproduce(tmp_path, local)
    try:
        # The embedded deployment's logs appear once the command has looked at the local default
        # and started its own; then someone else's secured deployment starts on the default.
        logs = tmp_path / ".cpt/logs/embedded"
        deadline = time.monotonic() + 120
        while not (logs.is_dir() and any(logs.glob("*.log"))):
            assert cmd.proc.poll() is None, cmd.stderr()
            assert time.monotonic() < deadline, "the embedded deployment never started"
            time.sleep(0.2)
        _secured_router(spawn, tmp_path, local)
        assert not (tmp_path / "out/sweep_lambda").exists(), "the sweeps began before the intruder"
        rc = cmd.proc.wait(timeout=540)
    finally:
        if cmd.proc.poll() is None:
            cmd.terminate()
        cmd.close()
    assert rc == 0, cmd.stderr()
    out = tmp_path / "out"
    summary = json.loads((out / "campaign/summary.json").read_text())
    assert summary["config"]["transport"] == "zenoh"
    assert {(c["field"], c["method"]) for c in summary["cells"]} >= {("S", "cvtf"), ("M", "bus")}
    assert all(c["runs"] == 1 for c in summary["cells"])
    assert sum(c["trackouts"] for c in summary["cells"]) > 0
    report = (out / "report.md").read_text()
    assert "cVTF has the highest sr in every field" in report
    # the shared learner beside the paper's methods, over the same deployment
    learner = json.loads((out / "learner/summary.json").read_text())
    assert learner["config"]["transport"] == "zenoh"
    assert {c["method"] for c in learner["cells"]} == {"cvtf-ctx", "cvtf-ctx-frozen"}
    assert "## The shared learner with fleet memory" in report
    for p in ("lambda", "delta", "epsilon", "gamma", "alpha"):
        assert (out / f"sweep_{p}/summary.json").exists()
    # One embedded deployment served the campaign and every sweep: its router (whose log each
    # start appends to) came alive once.
    routers = list(logs.glob("router-*.log"))
    assert len(routers) == 1, routers
    starts = [ln for ln in routers[0].read_text().splitlines() if _msg(ln) == "alive"]
    assert len(starts) == 1, starts


def _msg(line: str) -> object:
    try:
        rec = json.loads(line)
    except json.JSONDecodeError:
        return None
    return rec.get("msg") if isinstance(rec, dict) else None


def test_reproduce_refuses_before_any_run_beside_a_secured_default(
    tmp_path: Path, spawn: Callable[..., ServiceProcess]
) -> None:
    local = f"tcp/127.0.0.1:{free_port()}"
    _secured_router(spawn, tmp_path, local)
    cmd = _reproduce(tmp_path, local)
    try:
        rc = cmd.proc.wait(timeout=120)
    finally:
        if cmd.proc.poll() is None:
            cmd.terminate()
        cmd.close()
    assert rc == 2, cmd.stderr()
    assert "refused" in cmd.stderr()
    # Nothing was started or written: no embedded deployment, no run store, no outputs.
    assert not (tmp_path / ".cpt").exists()
    assert not (tmp_path / "out").exists()
