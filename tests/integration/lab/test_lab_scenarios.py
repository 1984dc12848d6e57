"""Issue 12 scenarios on four lab hosts (``deploy.lab.placement``): A router, tracker, world, vt0;
B robots 0-1; C robots 2-3; D replicas vt1, vt2. Each host runs its own ``cpt up``.

The scenarios share one placement (started once for the module, ~15 s) and leave it healed.
Runs are lock-step, so a run over the lab must give exactly what the same run gives in one
process, whatever the network does (delay, loss, a partitioned replica host). Figures (wall
time, cycle latency, convergence time) are ``bench/host_lab.py``'s job, not asserted here.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.lab import Lab
from deploy.lab.placement import Placement, start
from deploy.lab.scenarios import (
    SMALL,
    campaign,
    check_replicas,
    finish_run,
    inproc_campaign,
    inproc_run,
    run_metrics,
    start_run,
    wait_log,
)

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture(scope="module")
def placement() -> Iterator[Placement]:
    # A directory of its own, not under pytest's basetemp: the placement's tracker and
    # replicas keep their databases there for the whole module, and concurrent pytest
    # sessions of the same user prune each other's older basetemps.
    keep = os.environ.get("CPT_LAB_KEEP")  # a directory: keep the placement's logs there
    with contextlib.ExitStack() as stack:
        if keep:
            work = tempfile.mkdtemp(prefix="cpt-lab4-", dir=keep)
        else:
            work = stack.enter_context(tempfile.TemporaryDirectory(prefix="cpt-lab4-"))
        lab = stack.enter_context(Lab(4))
        yield start(lab, Path(work))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    return inproc_campaign(tmp_path_factory.mktemp("inproc") / "c", SMALL)


def test_placement_across_four_hosts_gives_the_in_process_cells(
    placement: Placement, reference: dict[str, object], tmp_path: Path
) -> None:
    got = campaign(placement, tmp_path / "c", SMALL)
    assert got["config"]["transport"] == "zenoh"  # type: ignore[index]
    assert got["cells"] == reference["cells"]
    assert got["paired"] == reference["paired"]


def test_delay_and_loss_on_the_robot_hosts_keep_the_cells(
    placement: Placement, reference: dict[str, object], tmp_path: Path
) -> None:
    lab = placement.lab
    b, c = lab.host("B"), lab.host("C")
    try:
        for h in (b, c):
            lab.shape(h, delay_ms=20, jitter_ms=5, loss_pct=1)
        got = campaign(placement, tmp_path / "c", SMALL)
    finally:
        for h in (b, c):
            lab.unshape(h)
    assert got["cells"] == reference["cells"]


def test_replica_host_partitioned_during_a_cvtf_run(placement: Placement, tmp_path: Path) -> None:
    lab = placement.lab
    b, c, d = lab.host("B"), lab.host("C"), lab.host("D")
    # 20 ms on the robot hosts paces the lock-step run (~20 cycles/s) so that it outlasts the cut.
    args = ["--field", "S", "--method", "cvtf", "--seed", "12", "--set", "time_limit_s=200",
            "--no-progress", "--name", "partd"]  # fmt: skip
    want = inproc_run(tmp_path / "ref", args)
    world_log = placement.workdir / "logs-A" / "world_sim-sim0.log"
    try:
        for h in (b, c):
            lab.shape(h, delay_ms=20)
        proc = start_run(placement, tmp_path / "run", args)
        wait_log(world_log, "run announced", run="partd-S-cvtf", timeout_s=60)
        lab.cut(d)  # D's tokens vanish after the lease: its replicas leave the writers' quorum
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=20)  # the partition lasts 20 s, or until the run ends
        lab.heal(d)
        got = finish_run(proc, tmp_path / "run")
    finally:
        lab.heal(d)
        for h in (b, c):
            lab.unshape(h)
    # A store operation that gave up during the cut made its robot stand still that cycle
    # (the run then differed from the in-process one): none may have failed.
    failed = [
        ln
        for host in ("B", "C")
        for log in (placement.workdir / f"logs-{host}").glob("robot_agent-*.log")
        for ln in log.read_text(errors="replace").splitlines()
        if '"cycle failed"' in ln and '"partd-S-cvtf"' in ln
    ]
    assert not failed, failed[0][:2000]
    assert run_metrics(got) == run_metrics(want), (got["ended"], got["dropped"])
    check = check_replicas(placement, expect=3)
    assert check["converged"], json.dumps(check)[:2000]
    assert check["databases"], "the cVTF run wrote nothing: the check would be empty"


def test_robot_host_partitioned_mid_run_is_dropped_and_rejoins(
    placement: Placement, tmp_path: Path
) -> None:
    lab = placement.lab
    b, c = lab.host("B"), lab.host("C")
    args = ["--field", "S", "--method", "bus", "--seed", "13", "--set", "time_limit_s=100",
            "--no-progress", "--name", "partc"]  # fmt: skip
    world_log = placement.workdir / "logs-A" / "world_sim-sim0.log"
    try:
        lab.shape(b, delay_ms=20)
        proc = start_run(placement, tmp_path / "run", args)
        wait_log(world_log, "run announced", run="partc-S-bus", timeout_s=60)
        lab.cut(c)
        dropped = wait_log(world_log, "robot dropped", run="partc-S-bus", timeout_s=30)
        got = finish_run(proc, tmp_path / "run")
    finally:
        lab.heal(c)
        lab.unshape(b)
    assert dropped["robot"] in (2, 3)
    assert sorted(got["ended"]["dropped"]) == [2, 3], got["dropped"]
    assert {d["robot"] for d in got["dropped"]} == {2, 3}  # recorded by the tracker, with reasons
    # Back on the network, C's robots take part in the next run.
    again = finish_run(
        start_run(placement, tmp_path / "next", [*args[:-1], "partc2"]), tmp_path / "next"
    )
    assert again["ended"]["dropped"] == []


def _router_pid(pl: Placement, router: str = "router/0") -> int:
    """The pid of A's router child, from the newest "child started" line of A's `cpt up`."""
    pids = []
    for line in pl.up["A"].lines:
        with contextlib.suppress(json.JSONDecodeError):
            rec = json.loads(line)
            if rec.get("msg") == "child started" and rec.get("child") == router:
                pids.append(int(rec["pid"]))
    assert pids, "A's cpt up logged no router start"
    return pids[-1]


def test_router_killed_mid_run_is_restarted_and_the_run_completes(
    placement: Placement, tmp_path: Path
) -> None:
    lab = placement.lab
    b = lab.host("B")
    args = ["--field", "S", "--method", "bus", "--seed", "14", "--set", "time_limit_s=100",
            "--no-progress", "--name", "rkill"]  # fmt: skip
    want = inproc_run(tmp_path / "ref", args)
    world_log = placement.workdir / "logs-A" / "world_sim-sim0.log"
    try:
        lab.shape(b, delay_ms=20)
        proc = start_run(placement, tmp_path / "run", args)
        wait_log(world_log, "run announced", run="rkill-S-bus", timeout_s=60)
        alive = '"msg": "child alive", "child": "router/0"'
        before = sum(alive in ln for ln in placement.up["A"].lines)
        os.kill(_router_pid(placement), signal.SIGKILL)
        got = finish_run(proc, tmp_path / "run")  # bounded: never hangs
    finally:
        lab.unshape(b)
    placement.up["A"].wait(alive, count=before + 1)  # the supervisor restarted the router
    # Every client lost its only router for the ~3 s of the restart; the world keeps robots
    # whose tokens vanished for 5 s (--drop-grace-s), the agents their simulator likewise, so
    # the robots are back in time and the lock-step run is the same run as in process.
    assert got["ended"]["dropped"] == [], got["dropped"]
    assert run_metrics(got) == run_metrics(want)
    # Services reconnect by themselves: the next run completes with every robot.
    again = finish_run(
        start_run(placement, tmp_path / "next", [*args[:-1], "rkill2"]), tmp_path / "next"
    )
    assert again["ended"]["dropped"] == []


def test_with_two_routers_killing_one_leaves_runs_completing(tmp_path: Path) -> None:
    with Lab(4) as lab:
        pl = start(lab, tmp_path / "w", routers=2)
        b = lab.host("B")
        args = ["--field", "S", "--method", "bus", "--seed", "15", "--set", "time_limit_s=100",
                "--no-progress", "--name", "tworouters"]  # fmt: skip
        world_log = pl.workdir / "logs-A" / "world_sim-sim0.log"
        lab.shape(b, delay_ms=20)
        proc = start_run(pl, tmp_path / "run", args)
        wait_log(world_log, "run announced", run="tworouters-S-bus", timeout_s=60)
        os.kill(_router_pid(pl), signal.SIGKILL)
        got = finish_run(proc, tmp_path / "run")
        assert got["ended"]["reason"] in ("timeout", "all_home")
        assert got["ended"]["dropped"] == []  # the robots failed over within the grace


def test_realtime_clock_across_hosts_counts_late_cycles(
    placement: Placement, tmp_path: Path
) -> None:
    lab = placement.lab
    b = lab.host("B")
    # Real time steps every cycle_s (0.5 s) whatever the robots do; B's commands take a
    # round trip of about 2 x 250 ms through the router on A, so many miss their tick.
    args = ["--field", "S", "--method", "bus", "--seed", "16", "--set", "time_limit_s=10",
            "--set", "clock=realtime", "--no-progress", "--name", "rt"]  # fmt: skip
    world_log = placement.workdir / "logs-A" / "world_sim-sim0.log"
    try:
        lab.shape(b, delay_ms=250, jitter_ms=50)
        got = finish_run(start_run(placement, tmp_path / "run", args), tmp_path / "run")
    finally:
        lab.unshape(b)
    ended = wait_log(world_log, "run ended", run="rt-S-bus", timeout_s=30)
    assert ended["clock"] == "realtime"
    assert got["ended"]["reason"] in ("timeout", "all_home")
    assert ended["late_commands"] > 0
