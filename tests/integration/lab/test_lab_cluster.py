"""A campaign on a Dask cluster across lab hosts (issue 21): the scheduler and the campaign on
host A, one ``dask worker`` on each of hosts B and C (``deploy.lab.dask_cluster``).

The cells must be those of ``--transport inproc`` outside the lab, also when host B goes down
(cable cut, every process killed) while it runs a task: the scheduler notices the silent worker
after its ``worker_ttl`` (10 s here), hands B's tasks to C, and every run is stored once.
"""

from __future__ import annotations

import sqlite3
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.lab import Lab
from deploy.lab.dask_cluster import DaskPlacement, campaign, campaign_losing_host, probe, start
from deploy.lab.scenarios import inproc_campaign

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(900)]

ARGS = ["--fields", "S", "--methods", "bus,cvtf", "--runs", "4", "--seed", "11",
        "--set", "time_limit_s=30", "--no-progress", "--name", "labc"]  # fmt: skip


@pytest.fixture
def dask_lab(tmp_path: Path) -> Iterator[DaskPlacement]:
    with Lab(3) as lab:
        yield start(lab, tmp_path / "logs")


@pytest.fixture(scope="module")
def reference() -> Iterator[dict[str, object]]:
    with tempfile.TemporaryDirectory(prefix="cpt-labc-ref-") as tmp:
        yield inproc_campaign(Path(tmp) / "c", ARGS)


def _stored_runs(db: Path) -> list[str]:
    con = sqlite3.connect(db)
    try:
        return [r for (r,) in con.execute("SELECT run FROM runs WHERE status = 'ended'")]
    finally:
        con.close()


def test_workers_on_two_hosts_give_the_in_process_cells(
    dask_lab: DaskPlacement, reference: dict[str, object], tmp_path: Path
) -> None:
    got = campaign(dask_lab, tmp_path / "c", ARGS)
    assert got["config"]["cluster"] == dask_lab.address
    assert got["cells"] == reference["cells"]
    assert got["paired"] == reference["paired"]
    assert len(_stored_runs(tmp_path / "c" / "runs.sqlite")) == 8


def test_a_worker_host_killed_mid_campaign_loses_no_run_and_counts_none_twice(
    dask_lab: DaskPlacement, reference: dict[str, object], tmp_path: Path
) -> None:
    out = tmp_path / "c"
    fig = campaign_losing_host(dask_lab, out, ARGS, "B")
    lost = fig["lost"]
    assert lost
    assert fig["killed_s"] < fig["wall_s"]
    got = fig["summary"]
    assert got["cells"] == reference["cells"]
    assert got["paired"] == reference["paired"]
    runs = _stored_runs(out / "runs.sqlite")
    assert len(runs) == 8
    # The task B held when it went down was run again, by C, and stored.
    lost_runs = {r for r in runs if any(k.startswith(f"cpt-run-{r}-") for k in lost)}
    assert len(lost_runs) == len(lost) >= 1
    sched_log = (tmp_path / "logs" / "scheduler-A.log").read_text(errors="replace")
    assert "Remove worker" in sched_log
    after = probe(dask_lab)
    assert set(after["workers"]) == {"C"}
