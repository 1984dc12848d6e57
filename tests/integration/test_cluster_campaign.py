"""Campaigns as tasks of a Dask cluster (``--cluster``, services/experiments/cluster.py): the
cells and the stored runs equal ``--transport inproc``'s, for plain runs and for fleet-memory
sequences; Ctrl-C leaves a consistent database that ``--resume`` completes.

Scheduler and workers on 127.0.0.1 (``LocalCluster``), the scheduler's HTTP server on a free
loopback port. The cross-host case (scheduler on one host, workers on two others, one killed
mid-campaign) is tests/integration/lab/test_lab_cluster.py.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
from conftest import free_port

from services.experiments.execution import Execution, run_campaign
from services.experiments.overrides import from_sets
from services.tracker.storage import RunStore

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(900)]

REPO = Path(__file__).resolve().parents[2]
SETS = ["time_limit_s=30"]


def _execution(**kw: Any) -> Execution:
    base: dict[str, Any] = {
        "runs": 2,
        "seed": 11,
        "overrides": from_sets(SETS),
        "transport": "inproc",
        "workers": 2,
        "progress": False,
        "name": "cl",
    }
    return Execution(**{**base, **kw})


def _stored(out: Path) -> dict[str, dict[str, Any]]:
    """Every stored run's record, its wall time aside (the only field the wirings may differ in)."""
    store = RunStore(out / "runs.sqlite")
    try:
        return {
            r.run: {k: v for k, v in r.to_json().items() if k != "wall_s"} for r in store.results()
        }
    finally:
        store.close()


@pytest.mark.parametrize("sequence", [0, 2])
def test_a_local_cluster_gives_the_cells_and_runs_of_inproc(tmp_path: Path, sequence: int) -> None:
    fields, methods = ["S"], ["bus", "cvtf"]
    ref, _ = run_campaign(_execution(sequence=sequence), fields, methods, tmp_path / "inproc")
    got, results = run_campaign(
        _execution(sequence=sequence, cluster="local"), fields, methods, tmp_path / "cluster"
    )
    assert sum(c["trackouts"] for c in ref["cells"]) > 0, "nothing to compare"
    assert got["cells"] == ref["cells"]
    assert got["paired"] == ref["paired"]
    assert got["config"]["cluster"] == "local"
    assert got["config"]["name"] == ref["config"]["name"]
    stored = _stored(tmp_path / "cluster")
    assert stored == _stored(tmp_path / "inproc")
    assert len(stored) == len(results) == 4
    if sequence:
        assert {r.request.memory_index for r in results} == {0, 1}


# Runs long enough (about a third of a second each in process) that Ctrl-C, sent as soon as the
# first is stored, lands while others are still under way: with 30 s runs a fast host finished
# all six between two looks at the database.
CAMPAIGN = ["campaign", "--fields", "S", "--methods", "bus,cvtf", "--runs", "3", "--seed", "11",
            "--name", "ci", "--set", "time_limit_s=120"]  # fmt: skip


def _rows(db: Path) -> list[tuple[str, str, str | None]]:
    con = sqlite3.connect(db)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        rows: list[tuple[str, str, str | None]] = con.execute(
            "SELECT run, status, result FROM runs ORDER BY run"
        ).fetchall()
        return rows
    finally:
        con.close()


def _some_run_in(db: Path) -> bool:
    """Some run is in the database yet. The file exists as soon as the campaign opens it, before
    its table does (seen once in CI: "no such table: runs" while the schema was being made)."""
    if not db.exists():
        return False
    try:
        return bool(_rows(db))
    except sqlite3.OperationalError as exc:
        if "no such table" in str(exc):
            return False
        raise


def test_ctrl_c_cancels_the_tasks_and_resume_completes_the_campaign(tmp_path: Path) -> None:
    out = tmp_path / "cluster"
    cmd = [sys.executable, "-m", "deploy", *CAMPAIGN, "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(
        [*cmd, "--cluster", "local", "--workers", "2"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own group, so Ctrl-C can be sent as a terminal sends it
    )
    db = out / "runs.sqlite"
    deadline = time.monotonic() + 400
    try:
        while not _some_run_in(db):
            assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
            assert time.monotonic() < deadline, "no run finished in 400 s"
            time.sleep(0.05)  # another process's database: polled
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)  # a failed wait leaves no campaign running
        proc.communicate()
        raise
    children = psutil.Process(proc.pid).children(recursive=True)
    assert children, "the local cluster's workers are this command's children"
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert b"KeyboardInterrupt" in err
    _, alive = psutil.wait_procs(children, timeout=30)
    assert not alive, f"left running after Ctrl-C: {alive}"
    rows = _rows(db)
    assert 1 <= len(rows) < 6, "interrupted, so neither none nor all of the 6 runs"
    assert all(status == "ended" and result and json.loads(result) for _, status, result in rows)
    kept = {r: json.loads(res)["wall_s"] for r, _, res in rows if res}

    done = subprocess.run(
        [*cmd, "--cluster", "local", "--workers", "2", "--resume"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    rows = _rows(db)
    assert len(rows) == 6
    # What was stored before the interrupt was kept, not run again (its wall time is the same).
    after = {r: json.loads(res)["wall_s"] for r, _, res in rows if res}
    assert {r: after[r] for r in kept} == kept

    ref = tmp_path / "inproc"
    done = subprocess.run(
        [*cmd[:-3], "--out", str(ref), "--no-progress", "--transport", "inproc", "--workers", "2"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads((out / "summary.json").read_text())
    want = json.loads((ref / "summary.json").read_text())
    assert got["cells"] == want["cells"]
    assert _stored(out) == _stored(ref)


def _probe(address: str, *args: str, timeout_s: float = 120) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, "-m", "deploy.lab.dask_probe", address, "--timeout-s", str(timeout_s),
         *args],
        cwd=REPO, capture_output=True, text=True, timeout=timeout_s + 60,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    data: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return data


def test_a_scheduler_by_address_survives_a_worker_killed_mid_task(tmp_path: Path) -> None:
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, the campaign joining
    by address; worker w1 SIGKILLed (with its nanny) while it runs a task: w2 runs it again,
    and the cells and stored runs are those of ``--transport inproc``."""
    dask = str(Path(sys.executable).with_name("dask"))
    port, http = free_port(), free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []

    def start(*cmd: str, name: str) -> None:
        log = (tmp_path / f"{name}.log").open("wb")
        procs.append(
            subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        )  # fmt: skip
        log.close()

    try:
        start(dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
              "--dashboard-address", f"127.0.0.1:{http}", name="scheduler")  # fmt: skip
        for w in ("w1", "w2"):
            start(dask, "worker", address, "--host", "127.0.0.1", "--name", w, "--nthreads", "1",
                  "--nworkers", "1", "--no-dashboard", name=w)  # fmt: skip
        _probe(address, "--workers", "2")
        out = tmp_path / "cluster"
        cmd = [sys.executable, "-m", "deploy", *CAMPAIGN, "--no-progress"]
        campaign = subprocess.Popen(
            [*cmd, "--out", str(out), "--cluster", address],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )  # fmt: skip
        lost = _probe(address, "--busy", "w1", timeout_s=300)["processing"]["w1"]
        assert lost
        os.killpg(procs[1].pid, signal.SIGKILL)  # w1: its nanny and its worker process
        _, err = campaign.communicate(timeout=600)
        assert campaign.returncode == 0, err.decode()[-3000:]
        assert set(_probe(address)["workers"]) == {"w2"}
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
    ref = tmp_path / "inproc"
    done = subprocess.run(
        [*cmd, "--out", str(ref), "--transport", "inproc", "--workers", "2"],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads((out / "summary.json").read_text())
    assert got["cells"] == json.loads((ref / "summary.json").read_text())["cells"]
    stored = _stored(out)
    assert stored == _stored(ref)
    assert any(k.startswith(f"cpt-run-{r}-") for r in stored for k in lost)
