"""The fault campaign (Jepsen style): a bounded nemesis against the four-host lab, then the checker.

    sudo .venv/bin/python bench/fault_campaign.py --minutes 10 [--seed 1] [--json out.json]

Needs root (network namespaces, deploy/lab/hosts.py). The placement of deploy/lab/placement.py
with two routers on A; each host's ``cpt up`` restarts what the nemesis kills. Workload while
the nemesis runs: robot runs back to back from host A (``cpt run``, cVTF and BUS in turn, 60 s
lock-step runs), and a store writer (``deploy.lab.writer``) writing one VT every 0.2 s through
the client the agents use and recording every acknowledged write.

Nemesis, every 3 to 8 s (seeded): SIGKILL a replica (A or D), a robot agent (B or C), the world
or one of the routers; cut a host (B, C or D) for 2 to 12 s; or delay one by 20 to 200 ms for 5
to 15 s. Then every fault is healed and the checker runs: every acknowledged write present on
every replica (writes lost must be 0), the replicas equal on every database, no run hung (a run
counts as hung if ``cpt run`` has not returned 400 s after it started: the run's limit plus the
run control's own margin).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from deploy.lab import Lab, unavailable
from deploy.lab.placement import Placement, start
from deploy.lab.scenarios import check_replicas

HUNG_AFTER_S = 400.0
RUN_LIMIT_S = 60


def _pid(pl: Placement, host: str, child: str) -> int | None:
    """The newest pid of ``child`` under host's ``cpt up``."""
    pid = None
    for line in pl.up[host].lines:
        with contextlib.suppress(json.JSONDecodeError, ValueError):
            rec = json.loads(line)
            if rec.get("msg") == "child started" and rec.get("child") == child:
                pid = int(rec["pid"])
    return pid


class RunLoop(threading.Thread):
    """Runs from host A back to back until stopped; each outcome recorded."""

    def __init__(self, pl: Placement, work: Path) -> None:
        super().__init__(daemon=True, name="run loop")
        self.pl, self.work = pl, work
        self.stop = threading.Event()
        self.outcomes: list[dict[str, Any]] = []

    def run(self) -> None:
        a = self.pl.lab.hosts[0]
        i = 0
        while not self.stop.is_set():
            i += 1
            method = "cvtf" if i % 2 else "bus"
            out = self.work / f"run{i}"
            proc = a.python(
                "deploy", "run", "--field", "S", "--method", method, "--seed", str(100 + i),
                "--set", f"time_limit_s={RUN_LIMIT_S}", "--no-progress", "--name", f"fc{i}",
                "--out", str(out), *self.pl.operator_args(), log=self.work / f"run{i}.log",
            )  # fmt: skip
            t0 = time.perf_counter()
            try:
                code = proc.wait(timeout=HUNG_AFTER_S)
            except Exception:
                proc.kill()
                self.outcomes.append({"run": i, "outcome": "hung"})
                continue
            wall = round(time.perf_counter() - t0, 1)
            if code == 0 and (out / "run.json").exists():
                ended = json.loads((out / "run.json").read_text())["ended"]
                kind = "aborted" if ended["reason"] == "aborted" else "completed"
                self.outcomes.append({"run": i, "outcome": kind, "reason": ended["reason"],
                                      "detail": ended.get("detail", ""), "dropped": ended["dropped"],
                                      "wall_s": wall})  # fmt: skip
            else:
                log = (self.work / f"run{i}.log").read_text(errors="replace").strip().splitlines()
                reason = next(
                    (ln for ln in reversed(log) if ln.startswith("cpt ")), log[-1] if log else ""
                )
                self.outcomes.append(
                    {"run": i, "outcome": "aborted", "reason": reason[:300], "wall_s": wall}
                )


def nemesis(pl: Placement, minutes: float, rng: random.Random, log: list[dict[str, Any]]) -> None:
    lab = pl.lab
    kills = {
        "kill replica": [("A", "vt_store/vt0"), ("D", "vt_store/vt1"), ("D", "vt_store/vt2")],
        "kill agent": [("B", "robot_agent/robots0-1"), ("C", "robot_agent/robots2-3")],
        "kill world": [("A", "world_sim/sim0")],
        "kill router": [("A", "router/0"), ("A", "router2/1")],
    }
    kinds = [*kills, "partition", "delay"]
    deadline = time.monotonic() + minutes * 60
    while time.monotonic() < deadline:
        time.sleep(rng.uniform(3.0, 8.0))  # the nemesis's own schedule
        kind = rng.choice(kinds)
        t = round(time.monotonic() - (deadline - minutes * 60), 1)
        if kind in kills:
            host, child = rng.choice(kills[kind])
            pid = _pid(pl, host, child)
            if pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            log.append({"t_s": t, "fault": kind, "target": f"{host}:{child}"})
        elif kind == "partition":
            h = lab.host(rng.choice("BCD"))
            hold = rng.uniform(2.0, 12.0)
            lab.cut(h)
            time.sleep(hold)
            lab.heal(h)
            log.append({"t_s": t, "fault": kind, "target": h.name, "for_s": round(hold, 1)})
        else:
            h = lab.host(rng.choice("BCD"))
            ms, hold = rng.uniform(20, 200), rng.uniform(5.0, 15.0)
            lab.shape(h, delay_ms=ms, jitter_ms=ms / 4)
            time.sleep(hold)
            lab.unshape(h)
            log.append(
                {
                    "t_s": t,
                    "fault": kind,
                    "target": h.name,
                    "delay_ms": round(ms),
                    "for_s": round(hold, 1),
                }
            )


def campaign(minutes: float, seed: int, work: Path) -> dict[str, Any]:
    rng = random.Random(seed)
    with Lab(4, seed=seed) as lab:
        pl = start(lab, work / "place", routers=2)
        a = lab.hosts[0]
        history = work / "acked.jsonl"
        history.touch()
        endpoints = "tcp/127.0.0.1:7447,tcp/127.0.0.1:7448"
        writer = a.python("deploy.lab.writer", "write", "--connect", endpoints,
                          "--history", str(history), log=work / "writer.log")  # fmt: skip
        runs = RunLoop(pl, work)
        runs.start()
        faults: list[dict[str, Any]] = []
        t0 = time.perf_counter()
        nemesis(pl, minutes, rng, faults)
        nemesis_s = time.perf_counter() - t0
        for h in lab.hosts:  # heal everything
            lab.heal(h)
            lab.unshape(h)
        runs.stop.set()
        runs.join(timeout=HUNG_AFTER_S + 30)
        writer.send_signal(signal.SIGTERM)
        writer.wait(timeout=60)
        wlog = (work / "writer.log").read_text().strip().splitlines()
        written = json.loads(next(ln for ln in reversed(wlog) if ln.startswith('{"attempted')))
        converged = check_replicas(pl, expect=3, timeout_s=60)
        done = a.run(sys.executable, "-m", "deploy.lab.writer", "verify", "--connect", endpoints,
                     "--history", str(history), timeout_s=180)  # fmt: skip
        verdict = json.loads(done.stdout) if done.stdout.strip() else {"error": done.stderr[-1000:]}
    outcomes = collections.Counter(o["outcome"] for o in runs.outcomes)
    return {
        "minutes": round(nemesis_s / 60, 2),
        "seed": seed,
        "faults_injected": len(faults),
        "faults_by_kind": dict(collections.Counter(f["fault"] for f in faults)),
        "writes_attempted": written["attempted"],
        "writes_acknowledged": written["acknowledged"],
        "writes_not_acknowledged": written["failed"],
        "writes_lost": verdict.get("lost_total"),
        "replicas_equal_on_writer_db": verdict.get("replicas_equal"),
        "replicas_converged_all_dbs": converged["converged"],
        "converge_s": converged["converge_s"],
        "runs_completed": outcomes.get("completed", 0),
        "runs_aborted": outcomes.get("aborted", 0),
        "runs_hung": outcomes.get("hung", 0),
        "abort_reasons": dict(
            collections.Counter(
                str(o.get("reason"))[:120] for o in runs.outcomes if o["outcome"] == "aborted"
            )
        ),
        "runs_with_dropped_robots": sum(1 for o in runs.outcomes if o.get("dropped")),
        "verify": verdict,
        "faults": faults,
    }


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--minutes", type=float, default=10.0, help="how long the nemesis runs")
    p.add_argument("--seed", type=int, default=1, help="seed of the nemesis and of the lab's wire")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args()
    if (why := unavailable()) is not None:
        print(f"host lab unavailable: {why}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="fault-campaign-") as tmp:
        fig = campaign(args.minutes, args.seed, Path(tmp))
    short = {k: v for k, v in fig.items() if k not in ("faults", "verify")}
    for k, v in short.items():
        print(f"{k:28} {v}")
    if args.json:
        args.json.write_text(json.dumps(fig, indent=1) + "\n")
    ok = fig["writes_lost"] == 0 and fig["runs_hung"] == 0 and fig["replicas_equal_on_writer_db"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
