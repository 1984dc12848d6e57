"""A Dask cluster across lab hosts: the scheduler on one host, ``dask worker`` on others, the
campaign (``cpt campaign --cluster ADDRESS``) on the scheduler's host (docs/experiments.md,
"On a cluster").

Every process is the engine's own command (``dask scheduler``, ``dask worker``) started inside a
host's namespace, bound to that host's lab address, so nothing leaves the lab. ``kill_host``
takes a worker host down the hard way: its cable is cut first, so the scheduler gets no FIN or
RST and must notice the loss by the missing heartbeats (``worker_ttl``), then every process in
it is SIGKILLed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy.lab.hosts import Host, Lab
from deploy.lab.scenarios import ScenarioError

DASK = str(Path(sys.executable).with_name("dask"))  # the engine's CLI, in this interpreter's env
PORT = 8786  # each host is a namespace of its own: Dask's default port cannot clash here


@dataclass
class DaskPlacement:
    lab: Lab
    scheduler: Host
    workers: list[Host]
    work: Path
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    @property
    def address(self) -> str:
        return f"tcp://{self.scheduler.addr}:{PORT}"


def start(
    lab: Lab,
    work: Path,
    scheduler: str = "A",
    workers: Sequence[str] = ("B", "C"),
    worker_ttl: str = "10s",
    timeout_s: float = 120.0,
) -> DaskPlacement:
    """The scheduler on ``scheduler``, one single-threaded worker on each of ``workers``; back
    once every worker has joined. ``worker_ttl``: how long the scheduler waits for a silent
    worker's heartbeat before it moves that worker's tasks (Dask's default is 5 minutes)."""
    a = lab.host(scheduler)
    pl = DaskPlacement(lab, a, [lab.host(w) for w in workers], work)
    pl.procs[a.name] = a.popen(
        DASK, "scheduler", "--host", a.addr, "--port", str(PORT),
        "--dashboard-address", f"{a.addr}:8787",
        log=work / f"scheduler-{a.name}.log",
        env={"DASK_DISTRIBUTED__SCHEDULER__WORKER_TTL": worker_ttl},
    )  # fmt: skip
    for h in pl.workers:
        pl.procs[h.name] = h.popen(
            DASK, "worker", pl.address, "--host", h.addr, "--name", h.name,
            "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
            log=work / f"worker-{h.name}.log",
        )  # fmt: skip
    probe(pl, "--workers", str(len(pl.workers)), timeout_s=timeout_s)
    return pl


def probe(pl: DaskPlacement, *args: str, timeout_s: float = 60.0) -> dict[str, Any]:
    """``deploy.lab.dask_probe`` on the scheduler's host: the workers and their tasks."""
    done = pl.scheduler.run(
        sys.executable, "-m", "deploy.lab.dask_probe", pl.address, "--timeout-s", str(timeout_s),
        *args, timeout_s=timeout_s + 60,
    )  # fmt: skip
    if done.returncode != 0:
        raise ScenarioError(
            f"dask probe {args} failed:\n{done.stdout[-2000:]}{done.stderr[-3000:]}"
        )
    data: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return data


def campaign_argv(pl: DaskPlacement, out: Path, args: Sequence[str]) -> list[str]:
    return [sys.executable, "-m", "deploy", "campaign", *args, "--out", str(out),
            "--cluster", pl.address]  # fmt: skip


def campaign(
    pl: DaskPlacement, out: Path, args: Sequence[str], timeout_s: float = 600
) -> dict[str, Any]:
    """``cpt campaign ARGS --cluster ADDRESS`` on the scheduler's host; its summary.json."""
    done = pl.scheduler.run(*campaign_argv(pl, out, args), timeout_s=timeout_s)
    if done.returncode != 0 or not (out / "summary.json").exists():
        raise ScenarioError(
            f"cpt campaign --cluster failed ({done.returncode}):\n{done.stderr[-3000:]}"
        )
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return data


def kill_host(pl: DaskPlacement, name: str) -> None:
    """Host ``name`` goes down: cable cut, then every process in it SIGKILLed."""
    h = pl.lab.host(name)
    pl.lab.cut(h)
    for pid in h.pids():
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while h.pids() and time.monotonic() < deadline:
        time.sleep(0.1)  # the kernel reaps them; nothing to wait on from here


def campaign_losing_host(
    pl: DaskPlacement, out: Path, args: Sequence[str], host: str = "B", timeout_s: float = 600
) -> dict[str, Any]:
    """``cpt campaign ARGS --cluster ADDRESS`` on the scheduler's host, with ``host`` killed
    (``kill_host``) as soon as it is running a task. Returns the summary, the keys of the tasks
    the host held (``lost``), when it was killed and when the campaign ended (s from its start)."""
    log = out.parent / f"{out.name}.log"
    t0 = time.monotonic()
    proc = pl.scheduler.popen(*campaign_argv(pl, out, args), log=log)
    try:
        busy = probe(pl, "--busy", host, timeout_s=300)
        kill_host(pl, host)
        killed_s = time.monotonic() - t0
        code = proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
    if code != 0 or not (out / "summary.json").exists():
        raise ScenarioError(
            f"cpt campaign --cluster failed ({code}):\n{log.read_text(errors='replace')[-3000:]}"
        )
    return {
        "summary": json.loads((out / "summary.json").read_text()),
        "lost": list(busy["processing"][host]),
        "killed_s": killed_s,
        "wall_s": time.monotonic() - t0,
    }
