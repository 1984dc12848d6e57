"""Issue 12 defects of ``cpt up`` as a real process: ready under user/password authentication,
no orphans after a SIGKILL, and a half-alive system refused rather than doubled."""

from __future__ import annotations

import os
import select
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import ServiceProcess, free_port

pytestmark = pytest.mark.integration

Spawn = Callable[..., ServiceProcess]


def _file(tmp: Path, endpoint: str, security: str = "") -> Path:
    f = tmp / "d.toml"
    f.write_text(
        f'[deployment]\nrouter = "{endpoint}"\n{security}'
        '[services.router]\nmodule = "services.runtime.router"\n'
        '[services.echo]\nmodule = "services.runtime.echo"\ncount = 2\nid_prefix = "e"\n'
        'args = ["--shutdown-s", "1"]\n'
    )
    return f


def _up(spawn: Spawn, tmp: Path, f: Path, *extra: str) -> ServiceProcess:
    return spawn(
        "deploy", "up", "-f", str(f), "--log-dir", str(tmp / "logs"), *extra,
        wait_alive=False, cwd=tmp, name="cpt up",
    )  # fmt: skip


def _gone(pid: int, timeout_s: float) -> bool:
    """Wait (bounded) for ``pid`` to exit: a pidfd becomes readable when it does."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        readable, _, _ = select.select([fd], [], [], timeout_s)
        return bool(readable)
    finally:
        os.close(fd)


def test_up_with_user_password_prints_ready(spawn: Spawn, tmp_path: Path) -> None:
    (tmp_path / "users.txt").write_text("cpt:s3cret\n")
    (tmp_path / "pw").write_text("s3cret\n")
    sec = '[security]\nuser = "cpt"\npassword_file = "pw"\nauth_dictionary = "users.txt"\n'
    up = _up(spawn, tmp_path, _file(tmp_path, f"tcp/127.0.0.1:{free_port()}", sec))
    rec = up.wait_log("ready", timeout_s=60)
    assert rec["processes"] == 3


def test_sigkilled_up_leaves_no_orphans_and_a_busy_endpoint_is_refused(
    spawn: Spawn, tmp_path: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    f = _file(tmp_path, endpoint)
    up = _up(spawn, tmp_path, f)
    up.wait_log("ready", timeout_s=60)
    pids = [int(str(r["pid"])) for r in up.lines if r.get("msg") == "child started"]
    assert len(pids) == 3

    # While it runs, a second `cpt up` on the same endpoint is refused with the reason.
    second = _up(spawn, tmp_path, f)
    assert second.proc.wait(timeout=60) == 1
    assert "already in use" in second.stderr()

    os.kill(up.proc.pid, signal.SIGKILL)
    up.proc.wait(timeout=10)
    orphans = [p for p in pids if not _gone(p, timeout_s=20)]
    assert orphans == [], f"children outlived their SIGKILLed supervisor: {orphans}"

    again = _up(spawn, tmp_path, f)  # the endpoint is free again: a clean start
    again.wait_log("ready", timeout_s=60)
