"""Steps the lab's scenarios share (integration tests and ``bench/host_lab.py``).

Every experiment command runs on host A (where the operator sits, next to the router) with the
placement's router endpoints; the in-process reference runs outside the lab with the same
arguments and ``--transport inproc``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from deploy.lab.hosts import REPO
from deploy.lab.placement import Placement

SMALL = ["--fields", "S", "--methods", "bus,cvtf", "--runs", "1", "--seed", "11",
         "--set", "time_limit_s=40", "--no-progress", "--name", "lab"]  # fmt: skip


class ScenarioError(RuntimeError):
    """A command of a scenario failed; the message holds its output."""


def _json_or_fail(done: subprocess.CompletedProcess[str], what: str, path: Path) -> dict[str, Any]:
    if done.returncode != 0 or not path.exists():
        raise ScenarioError(
            f"{what} failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
        )
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def campaign(pl: Placement, out: Path, args: list[str], timeout_s: float = 600) -> dict[str, Any]:
    """``cpt campaign ARGS`` over the bus from host A; its summary.json."""
    a = pl.lab.hosts[0]
    done = a.run(
        sys.executable, "-m", "deploy", "campaign", *args, "--out", str(out),
        *pl.operator_args(), timeout_s=timeout_s,
    )  # fmt: skip
    return _json_or_fail(done, "cpt campaign (lab)", out / "summary.json")


def inproc_campaign(out: Path, args: list[str], timeout_s: float = 600) -> dict[str, Any]:
    """The same campaign in one process, outside the lab: the reference."""
    done = subprocess.run(
        [sys.executable, "-m", "deploy", "campaign", *args, "--out", str(out),
         "--transport", "inproc"],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO,
    )  # fmt: skip
    return _json_or_fail(done, "cpt campaign (inproc)", out / "summary.json")


def start_run(pl: Placement, out: Path, args: list[str]) -> subprocess.Popen[bytes]:
    """``cpt run ARGS`` over the bus from host A, in the background (its run.json at the end)."""
    a = pl.lab.hosts[0]
    return a.python(
        "deploy", "run", *args, "--out", str(out), *pl.operator_args(),
        log=out.parent / f"{out.name}.log",
    )  # fmt: skip


def finish_run(proc: subprocess.Popen[bytes], out: Path, timeout_s: float = 300) -> dict[str, Any]:
    code = proc.wait(timeout=timeout_s)
    log = out.parent / f"{out.name}.log"
    if code != 0 or not (out / "run.json").exists():
        text = log.read_text(errors="replace")[-3000:] if log.exists() else ""
        raise ScenarioError(f"cpt run failed ({code}):\n{text}")
    data: dict[str, Any] = json.loads((out / "run.json").read_text())
    return data


def inproc_run(out: Path, args: list[str], timeout_s: float = 300) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, "-m", "deploy", "run", *args, "--out", str(out), "--transport", "inproc"],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO,
    )  # fmt: skip
    return _json_or_fail(done, "cpt run (inproc)", out / "run.json")


def wait_log(path: Path, msg: str, timeout_s: float = 60.0, **fields: object) -> dict[str, Any]:
    """Block until the JSON-lines log at ``path`` holds a line with ``msg`` (and ``fields``)."""
    deadline = time.monotonic() + timeout_s
    pos = 0
    buf = ""
    while True:
        if path.exists():
            with path.open() as f:
                f.seek(pos)
                buf += f.read()
                pos = f.tell()
            *complete, buf = buf.split("\n")
            for line in complete:
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if rec.get("msg") == msg and all(rec.get(k) == v for k, v in fields.items()):
                    return dict(rec)
        if time.monotonic() > deadline:
            raise ScenarioError(f"{path}: no {msg!r} {fields} within {timeout_s} s")
        time.sleep(0.05)  # a log file written by another process: no event to wait on


def check_replicas(
    pl: Placement, expect: int = 3, timeout_s: float = 30.0, since: float | None = None
) -> dict[str, Any]:
    """``deploy.lab.checker`` on host A: do all replicas hold the same writes (and how soon
    after ``since``, an epoch time)?"""
    a = pl.lab.hosts[0]
    when = ["--since", repr(since)] if since is not None else []
    done = a.run(
        sys.executable, "-m", "deploy.lab.checker", *pl.connect_args(), "--expect", str(expect),
        "--timeout-s", str(timeout_s), *when, timeout_s=timeout_s + 30,
    )  # fmt: skip
    if not done.stdout.strip():
        raise ScenarioError(f"checker failed:\n{done.stderr[-3000:]}")
    data: dict[str, Any] = json.loads(done.stdout)
    return data


def start_checker(pl: Placement, expect: int = 3, timeout_s: float = 90.0) -> subprocess.Popen[str]:
    """``deploy.lab.checker`` on host A in the background (e.g. started during a partition, so
    that its own start-up is not in the convergence it measures); ``checker_result`` reads it."""
    a = pl.lab.hosts[0]
    return subprocess.Popen(
        a.argv(sys.executable, "-m", "deploy.lab.checker", *pl.connect_args(),
               "--expect", str(expect), "--timeout-s", str(timeout_s)),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=REPO,
    )  # fmt: skip


def checker_result(proc: subprocess.Popen[str], timeout_s: float = 120.0) -> dict[str, Any]:
    out, _ = proc.communicate(timeout=timeout_s)
    if not out.strip():
        raise ScenarioError(f"checker printed nothing (exit {proc.returncode})")
    data: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return data


def run_metrics(run: dict[str, Any]) -> dict[str, Any]:
    """The parts of a run.json two runs must share to count as the same run."""
    return {
        "metrics": run["metrics"],
        "ended": {k: run["ended"][k] for k in ("reason", "k", "t_s")},
    }
