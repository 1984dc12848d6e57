"""Benchmark: the issue-12 scenarios on four network-namespace hosts, with their figures.

    sudo .venv/bin/python bench/host_lab.py [--only placement,delay,...] [--json out.json]

Needs root (network namespaces; see deploy/lab/hosts.py). The placement (A: router, tracker,
world, vt0; B: robots 0-1; C: robots 2-3; D: vt1, vt2) is started once with one ``cpt up`` per
host, then each scenario runs on it and prints what it measured:

- placement: a small campaign over the lab vs in process (identical cells?), wall times;
- delay: wall time and cycle latency of one lock-step run, plain and with 20 +- 5 ms and 1 % loss
  on B and C (identical result?);
- partition_d: D cut for 20 s during a cVTF run: result unchanged?, replicas' convergence time
  after the heal, VTs held;
- partition_c: C cut mid-run: time from the cut to the drop, robots dropped, next run complete?;
- router_kill: the router SIGKILLed mid-run: outcome, time until the supervisor's new router is
  alive, next run complete?;
- two_routers: a placement with two routers on A, one killed mid-run: outcome, robots dropped;
- realtime: late commands per robot-cycle of real-time runs with 0, 20 and 250 ms on B;
- security: a secured deployment on a two-host lab, probed from the other host: tried, refused;
- cluster: a three-host lab of its own, a Dask scheduler and the campaign on A, one worker on
  each of B and C (``--cluster``): the campaign plain, then with B cut and killed while it runs
  a task: identical cells?, wall times, when B was killed, the tasks it held.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from deploy.lab import Lab, dask_cluster, unavailable
from deploy.lab.placement import Placement, start
from deploy.lab.scenarios import (
    SMALL,
    campaign,
    checker_result,
    finish_run,
    inproc_campaign,
    inproc_run,
    run_metrics,
    start_checker,
    start_run,
    wait_log,
)
from deploy.security.init import init, parse_hosts

Figures = dict[str, Any]


def _ts(rec: dict[str, Any]) -> float:
    return datetime.datetime.fromisoformat(str(rec["ts"])).timestamp()


def _run_args(name: str, method: str = "bus", seed: int = 21, limit: int = 200) -> list[str]:
    return ["--field", "S", "--method", method, "--seed", str(seed),
            "--set", f"time_limit_s={limit}", "--no-progress", "--name", name]  # fmt: skip


def _cycle_ms(run: dict[str, Any]) -> float:
    return 1000.0 * float(run["wall_s"]) / max(1, int(run["ended"]["k"]))


def placement_fig(pl: Placement, tmp: Path) -> Figures:
    t = time.perf_counter()
    ref = inproc_campaign(tmp / "pl-ref", SMALL)
    inproc_s = time.perf_counter() - t
    t = time.perf_counter()
    got = campaign(pl, tmp / "pl-lab", SMALL)
    return {"identical_cells": got["cells"] == ref["cells"], "lab_wall_s": round(time.perf_counter() - t, 2),
            "inproc_wall_s": round(inproc_s, 2)}  # fmt: skip


def delay_fig(pl: Placement, tmp: Path) -> Figures:
    args = _run_args("delay", limit=60)
    ref = inproc_run(tmp / "d-ref", args)
    out: Figures = {}
    for label, shape in (("plain", None), ("20+-5ms_1pct_loss", (20, 5, 1))):
        for h in (pl.lab.host("B"), pl.lab.host("C")):
            if shape:
                pl.lab.shape(h, delay_ms=shape[0], jitter_ms=shape[1], loss_pct=shape[2])
        try:
            run = finish_run(start_run(pl, tmp / f"d-{label}", args), tmp / f"d-{label}")
        finally:
            for h in (pl.lab.host("B"), pl.lab.host("C")):
                pl.lab.unshape(h)
        out[label] = {"identical": run_metrics(run) == run_metrics(ref), "wall_s": round(run["wall_s"], 2),
                      "cycles": run["ended"]["k"], "cycle_ms": round(_cycle_ms(run), 1)}  # fmt: skip
    return out


def _after(at: float | None, t0: float) -> float | None:
    return None if at is None else round(at - t0, 3)


def partition_d_fig(pl: Placement, tmp: Path) -> Figures:
    lab = pl.lab
    b, c, d = lab.host("B"), lab.host("C"), lab.host("D")
    args = _run_args("bpartd", method="cvtf", seed=22, limit=300)
    ref = inproc_run(tmp / "pd-ref", args)
    log = pl.workdir / "logs-A" / "world_sim-sim0.log"
    for h in (b, c):
        lab.shape(h, delay_ms=20)
    try:
        proc = start_run(pl, tmp / "pd", args)
        wait_log(log, "run announced", run="bpartd-S-cvtf")
        lab.cut(d)
        t_cut = time.perf_counter()
        # More than the run's few VTs for D to catch up: a writer on A during the cut only.
        writer = lab.hosts[0].python(
            "deploy.lab.writer", "write", *pl.connect_args(), "--db", "bpartd-writes",
            "--rate-hz", "20", "--history", str(tmp / "pd-acked.jsonl"), log=tmp / "pd-writer.log",
        )  # fmt: skip
        # The checker watches from inside the cut, once D's tokens are gone (the lease is 6 s),
        # so its figures count from the heal itself, without its own start-up.
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)
        checker = start_checker(pl, expect=3, timeout_s=90)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=max(0.0, 20 - (time.perf_counter() - t_cut)))
        writer.send_signal(signal.SIGTERM)
        writer.wait(timeout=30)
        lab.heal(d)
        healed = time.time()
        cut_s = time.perf_counter() - t_cut
        run_ended_before_heal = proc.poll() is not None
        check = checker_result(checker)
        got = finish_run(proc, tmp / "pd")
    finally:
        lab.heal(d)
        for h in (b, c):
            lab.unshape(h)
    sizes = {db: sorted({v[0] for v in per.values()}) for db, per in check["databases"].items()}
    return {"result_unchanged": run_metrics(got) == run_metrics(ref), "cut_s": round(cut_s, 1),
            "run_wall_s": round(got["wall_s"], 1), "run_ended_during_cut": run_ended_before_heal,
            "converged": check["converged"],
            "converge_s_after_heal": _after(check["converged_at"], healed),
            "replicas_back_s_after_heal": _after(check["alive_at"], healed),
            "databases": len(sizes), "vts_in_run_db": [s for db, s in sizes.items() if "bpartd-S" in db],
            "writes_during_cut": sizes.get("bpartd-writes")}  # fmt: skip


def partition_c_fig(pl: Placement, tmp: Path) -> Figures:
    lab = pl.lab
    b, c = lab.host("B"), lab.host("C")
    log = pl.workdir / "logs-A" / "world_sim-sim0.log"
    lab.shape(b, delay_ms=20)
    try:
        proc = start_run(pl, tmp / "pc", _run_args("bpartc", seed=23))
        wait_log(log, "run announced", run="bpartc-S-bus")
        t_cut = time.time()
        lab.cut(c)
        dropped = wait_log(log, "robot dropped", run="bpartc-S-bus")
        got = finish_run(proc, tmp / "pc")
    finally:
        lab.heal(c)
        lab.unshape(b)
    nxt = finish_run(
        start_run(pl, tmp / "pc2", _run_args("bpartc2", seed=24, limit=40)), tmp / "pc2"
    )
    return {"cut_to_drop_s": round(_ts(dropped) - t_cut, 2), "dropped": got["ended"]["dropped"],
            "reasons": sorted({d["reason"] for d in got["dropped"]}), "end": got["ended"]["reason"],
            "next_run_dropped": nxt["ended"]["dropped"]}  # fmt: skip


def _router_pid(pl: Placement) -> int:
    pids = []
    for line in pl.up["A"].lines:
        with contextlib.suppress(json.JSONDecodeError):
            rec = json.loads(line)
            if rec.get("msg") == "child started" and rec.get("child") == "router/0":
                pids.append(int(rec["pid"]))
    return pids[-1]


def _kill_router_mid_run(pl: Placement, tmp: Path, name: str) -> Figures:
    b = pl.lab.host("B")
    log = pl.workdir / "logs-A" / "world_sim-sim0.log"
    alive = '"msg": "child alive", "child": "router/0"'
    before = sum(alive in ln for ln in pl.up["A"].lines)
    pl.lab.shape(b, delay_ms=20)
    try:
        proc = start_run(pl, tmp / name, _run_args(name, seed=25))
        wait_log(log, "run announced", run=f"{name}-S-bus")
        t_kill = time.time()
        os.kill(_router_pid(pl), signal.SIGKILL)
        code = proc.wait(timeout=300)
        run_s = time.time() - t_kill
    finally:
        pl.lab.unshape(b)
    back = json.loads(pl.up["A"].wait(alive, count=before + 1))
    out: Figures = {
        "router_back_after_s": round(_ts(back) - t_kill, 2),
        "run_end_after_kill_s": round(run_s, 1),
    }
    if code == 0:
        got = json.loads((tmp / name / "run.json").read_text())
        out |= {"outcome": got["ended"]["reason"], "dropped": got["ended"]["dropped"]}
    else:
        tail = (tmp / f"{name}.log").read_text(errors="replace").strip().splitlines()
        out |= {"outcome": "failed", "message": tail[-1][:300] if tail else ""}
    nxt = finish_run(
        start_run(pl, tmp / f"{name}2", _run_args(f"{name}2", seed=26, limit=40)), tmp / f"{name}2"
    )
    out["next_run"] = {"end": nxt["ended"]["reason"], "dropped": nxt["ended"]["dropped"]}
    return out


def router_kill_fig(pl: Placement, tmp: Path) -> Figures:
    return _kill_router_mid_run(pl, tmp, "brkill")


def two_routers_fig(_: Placement, tmp: Path) -> Figures:
    with Lab(4) as lab:
        pl2 = start(lab, tmp / "two", routers=2)
        return _kill_router_mid_run(pl2, tmp, "btwo")


def realtime_fig(pl: Placement, tmp: Path) -> Figures:
    b = pl.lab.host("B")
    log = pl.workdir / "logs-A" / "world_sim-sim0.log"
    out: Figures = {}
    for delay in (0, 20, 250):
        name = f"brt{delay}"
        args = [*_run_args(name, seed=27, limit=15), "--set", "clock=realtime"]
        if delay:
            pl.lab.shape(b, delay_ms=delay, jitter_ms=delay / 5)
        try:
            got = finish_run(start_run(pl, tmp / name, args), tmp / name)
        finally:
            pl.lab.unshape(b)
        ended = wait_log(log, "run ended", run=f"{name}-S-bus")
        robot_cycles = 4 * max(1, int(ended["k"]))
        out[f"{delay}ms_on_B"] = {"late_commands": ended["late_commands"], "robot_cycles": robot_cycles,
                                  "late_share": round(ended["late_commands"] / robot_cycles, 3),
                                  "wall_s": round(got["wall_s"], 1)}  # fmt: skip
    return out


def security_fig(_: Placement, tmp: Path) -> Figures:
    with Lab(2) as lab:
        a, b = lab.hosts
        sec = tmp / "secure"
        init(sec, parse_hosts([f"A={a.addr}", f"B={b.addr}"]))
        up = a.python("deploy", "up", "-f", str(sec / "deployment.toml"), "--router-listen",
                      "tls/0.0.0.0:7447", "--log-dir", str(tmp / "sec-logs"), log=tmp / "sec-up.log")  # fmt: skip
        wait_log(tmp / "sec-up.log", "ready", timeout_s=120)
        done = b.run(sys.executable, "-m", "deploy.security.probe", "--security", str(sec),
                     "--router", f"tls/{a.addr}:7447", timeout_s=120)  # fmt: skip
        up.send_signal(signal.SIGTERM)
        rep = json.loads(done.stdout)
        return {"tried": rep["tried"], "refused": rep["refused"], "as_expected": rep["as_expected"],
                "refused_attempts": [x["name"] for x in rep["attempts"] if x["outcome"] == "refused"]}  # fmt: skip


def cluster_fig(_: Placement, tmp: Path) -> Figures:
    args = ["--fields", "S", "--methods", "bus,cvtf", "--runs", "4", "--seed", "11",
            "--set", "time_limit_s=30", "--no-progress", "--name", "labc"]  # fmt: skip
    ref = inproc_campaign(tmp / "cluster-ref", args)
    with Lab(3) as lab:
        t = time.perf_counter()
        pl = dask_cluster.start(lab, tmp / "cluster-logs")
        up = time.perf_counter() - t
        t = time.perf_counter()
        plain = dask_cluster.campaign(pl, tmp / "cluster-plain", args)
        plain_s = time.perf_counter() - t
        lost = dask_cluster.campaign_losing_host(pl, tmp / "cluster-kill", args, "B")
    return {
        "cluster_up_s": round(up, 1),
        "plain_identical": plain["cells"] == ref["cells"],
        "plain_s": round(plain_s, 1),
        "killed_identical": lost["summary"]["cells"] == ref["cells"],
        "b_killed_at_s": round(lost["killed_s"], 1),
        "killed_s": round(lost["wall_s"], 1),
        "tasks_lost_with_b": lost["lost"],
    }


SCENARIOS: dict[str, Callable[[Placement, Path], Figures]] = {
    "placement": placement_fig, "delay": delay_fig, "partition_d": partition_d_fig,
    "partition_c": partition_c_fig, "router_kill": router_kill_fig, "realtime": realtime_fig,
    "two_routers": two_routers_fig, "security": security_fig, "cluster": cluster_fig,
}  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--only", default=",".join(SCENARIOS), help="comma list of scenarios")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args()
    if (why := unavailable()) is not None:
        print(f"host lab unavailable: {why}", file=sys.stderr)
        return 2
    names = [n for n in args.only.split(",") if n]
    figures: dict[str, Figures] = {}
    with tempfile.TemporaryDirectory(prefix="host-lab-") as tmp_name, Lab(4) as lab:
        tmp = Path(tmp_name)
        t = time.perf_counter()
        pl = start(lab, tmp / "place")
        print(f"placement up on 4 hosts in {time.perf_counter() - t:.1f} s", flush=True)
        for name in names:
            t = time.perf_counter()
            try:
                figures[name] = SCENARIOS[name](pl, tmp)
            except Exception as exc:  # a benchmark reports a failed scenario and goes on
                figures[name] = {"error": f"{type(exc).__name__}: {str(exc)[:500]}"}
            figures[name]["scenario_s"] = round(time.perf_counter() - t, 1)
            print(f"{name}: {json.dumps(figures[name])}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
