"""A campaign killed outright takes its local pool's workers with it.

``cpt campaign --workers 2`` runs its runs in spawned worker processes. Killed with SIGKILL (or
SIGTERM, which runs no clean-up either), the parent cannot shut its pool down; before the
lifeline each worker then waited for ever on a queue nobody would fill, re-parented to init.
Each worker now asks the kernel for SIGTERM when the campaign dies (services/runtime/lifeline.py).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_pool_workers_die_with_a_killed_campaign(tmp_path: Path, sig: signal.Signals) -> None:
    cmd = [
        sys.executable, "-m", "deploy.cli", "campaign", "--fields", "S", "--methods", "bus",
        "--runs", "8", "--workers", "2", "--transport", "inproc", "--no-progress",
        "--out", str(tmp_path / "out"),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    workers: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            workers = [c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]
            if len(workers) == 2:
                break
            time.sleep(0.1)
        assert len(workers) == 2, "the campaign did not start its two workers"
        time.sleep(1.0)  # the workers' initializer (the lifeline) runs as they start
        os.kill(proc.pid, sig)
        proc.wait(timeout=10)
        _, alive = psutil.wait_procs(workers, timeout=15)
        assert not alive, f"workers outlived the campaign: {[p.pid for p in alive]}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # a failed check must not leave them behind either
            if w.is_running():
                w.kill()
