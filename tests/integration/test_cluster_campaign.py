"""Campaigns as tasks of a Dask cluster (``--cluster``, services/experiments/cluster.py): the
cells and the stored runs equal ``--transport inproc``'s, for plain runs and for fleet-memory
sequences; Ctrl-C leaves a consistent database that ``--resume`` completes.

Scheduler and workers on 127.0.0.1 (``LocalCluster``), the scheduler's HTTP server on a free
loopback port. The cross-host case (scheduler on one host, workers on two others, one killed
mid-campaign) is tests/integration/lab/test_lab_cluster.py.
"""

from __future__ import annotations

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


CAMPAIGN = ["campaign", "--fields", "S", "--methods", "bus,cvtf", "--runs", "3", "--seed", "11",
            "--name", "ci", *(a for s in SETS for a in ("--set", s))]  # fmt: skip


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
    while not (db.exists() and _rows(db)):
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        assert time.monotonic() < deadline, "no run finished in 400 s"
        time.sleep(0.5)  # another process's database: polled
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
