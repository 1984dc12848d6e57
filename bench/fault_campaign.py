"""The fault campaign (Jepsen style): a bounded nemesis against the four-host lab, then the checker.

    sudo .venv/bin/python bench/fault_campaign.py --minutes 10 [--seed 1] [--json out.json]
    sudo .venv/bin/python bench/fault_campaign.py --nemesis malicious --minutes 5 [--control]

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

``--nemesis malicious``: the same workload on the *secured* placement
(``deploy.lab.placement.start_secured``: one identity per robot-agent process, TLS, the
router's access control), with one router and no crash faults; the nemesis is a malicious robot
(``deploy.lab.attacker``) on host B holding agent ``robots0-1``'s credentials, beside the real
one, for ``--minutes``: forged Track-Outs, behaviour events, finishes and commands (at the
current cycle, ``done`` set) for agent ``robots2-3``'s robots on every key it can name, forged
liveliness tokens, VT writes at order 2**62 into every run's database and the writer's, and
floods of wrong-cycle and undecodable messages. The writer writes as ``agent-robots2-3``. The
checker then reports:

- acknowledged writes lost (must be 0) and the replicas agreeing on every database;
- results changed by another identity (must be 0): every completed run is run again in process
  with the same arguments and its run.json compared field by field (metrics, end, Track-Outs,
  events, dropped, collisions, trajectory); a lock-step run is deterministic, and the attacker
  sends nothing its own identity may do to a run, so any difference is a forgery that got
  through (``--control`` makes the attacker also stop its own robots, which its identity may:
  then the check must find changed runs). Also counted: the forged Track-Outs (their indices
  start at ``attacker.FORGED_INDEX``) in the runs' records, huge-order writes some replica
  acknowledged, forged tokens another session saw (all must be 0);
- the refusals: the replicas' ``ErrorReply`` codes to the huge-order writes, and the
  world's, tracker's and replica's log lines (rate-limited summaries) against what was sent.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from deploy.lab import Lab, unavailable
from deploy.lab.attacker import FORGED_INDEX
from deploy.lab.hosts import REPO, Host
from deploy.lab.placement import Placement, start, start_secured
from deploy.lab.scenarios import check_replicas

HUNG_AFTER_S = 400.0
RUN_LIMIT_S = 60
ATTACKER = "robots0-1"  # the agent process whose credentials the malicious robot holds
WRITER = "agent-robots2-3"  # the store writer writes as the other agent (a store client)


def _pid(pl: Placement, host: str, child: str) -> int | None:
    """The newest pid of ``child`` under host's ``cpt up``."""
    pid = None
    for line in pl.up[host].lines:
        with contextlib.suppress(json.JSONDecodeError, ValueError):
            rec = json.loads(line)
            if rec.get("msg") == "child started" and rec.get("child") == child:
                pid = int(rec["pid"])
    return pid


def run_args(i: int, method: str) -> list[str]:
    """The ``cpt run`` arguments of the campaign's i-th run (its in-process re-run's too)."""
    return ["--field", "S", "--method", method, "--seed", str(100 + i),
            "--set", f"time_limit_s={RUN_LIMIT_S}", "--no-progress", "--name", f"fc{i}"]  # fmt: skip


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
            args = run_args(i, method)
            proc = a.python(
                "deploy", "run", *args, "--out", str(out), *self.pl.operator_args(),
                log=self.work / f"run{i}.log",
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
                                      "wall_s": wall, "args": args, "out": str(out)})  # fmt: skip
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


def _wind_down(
    a: Host,
    pl: Placement,
    runs: RunLoop,
    writer: subprocess.Popen[bytes],
    work: Path,
    history: Path,
    connect: list[str],
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """After the nemesis: stop the runs and the writer, then the checker's three figures (the
    writer's last count, whether the replicas converged, and its verdict on the history)."""
    runs.stop.set()
    runs.join(timeout=HUNG_AFTER_S + 30)
    writer.send_signal(signal.SIGTERM)
    writer.wait(timeout=60)
    wlog = (work / "writer.log").read_text().strip().splitlines()
    written = json.loads(next(ln for ln in reversed(wlog) if ln.startswith('{"attempted')))
    converged = check_replicas(pl, expect=3, timeout_s=60)
    done = a.run(sys.executable, "-m", "deploy.lab.writer", "verify", *connect,
                 "--history", str(history), timeout_s=180)  # fmt: skip
    verdict = json.loads(done.stdout) if done.stdout.strip() else {"error": done.stderr[-1000:]}
    return written, converged, verdict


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
        written, converged, verdict = _wind_down(
            a, pl, runs, writer, work, history, ["--connect", endpoints]
        )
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


SAME = ("metrics", "ended", "trackouts", "events", "dropped", "collisions", "trajectory")


def _log_figures(path: Path) -> dict[str, Any]:
    """A child's log (with its rotated files): bytes, lines, refusal lines and the refusals they
    stand for, per reason (a lower bound: those after a reason's last line are not yet written)."""
    files = sorted(path.parent.glob(path.name + "*"))
    lines = refusal_lines = 0
    counted: dict[str, int] = {}
    size = 0
    for f in files:
        size += f.stat().st_size
        for ln in f.read_text(errors="replace").splitlines():
            lines += 1
            with contextlib.suppress(json.JSONDecodeError, AttributeError, TypeError):
                rec = json.loads(ln)
                if isinstance(rec.get("events"), int):  # a refusal's throttled summary line
                    refusal_lines += 1
                    why = str(rec.get("reason"))
                    why = why if len(why) <= 24 else str(rec.get("msg"))
                    counted[why] = counted.get(why, 0) + rec["events"]
    return {"bytes": size, "lines": lines, "refusal_lines": refusal_lines, "refused": counted}


def forged_in(run: dict[str, Any]) -> int:
    """Records of a run.json the attacker forged (its Track-Out indices start at FORGED_INDEX)."""
    return sum(1 for t in run.get("trackouts", []) if int(t.get("index", 0)) >= FORGED_INDEX)


def baseline_diffs(outcomes: list[dict[str, Any]], work: Path) -> list[dict[str, Any]]:
    """Each completed run again, in process with the same arguments: which fields differ."""
    out = []
    for o in outcomes:
        if o["outcome"] != "completed":
            continue
        ref = work / f"ref{o['run']}"
        done = subprocess.run(
            [sys.executable, "-m", "deploy", "run", *o["args"], "--transport", "inproc",
             "--out", str(ref)], capture_output=True, text=True, timeout=600, cwd=REPO,
        )  # fmt: skip
        if done.returncode != 0 or not (ref / "run.json").exists():
            out.append({"run": o["run"], "error": done.stderr[-500:]})
            continue
        got = json.loads((Path(o["out"]) / "run.json").read_text())
        want = json.loads((ref / "run.json").read_text())
        out.append({
            "run": o["run"], "method": o["args"][3], "forged_records": forged_in(got),
            "differs": [f for f in SAME if got.get(f) != want.get(f)],
            "trackouts": len(got.get("trackouts", [])), "sr": got["metrics"].get("sr"),
        })  # fmt: skip
    return out


def malicious_campaign(
    minutes: float, seed: int, work: Path, control: bool = False
) -> dict[str, Any]:
    """The malicious-robot nemesis (module docstring) on the secured placement."""
    with Lab(4, seed=seed) as lab:
        pl = start_secured(lab, work / "place")
        a, b = lab.hosts[0], lab.hosts[1]
        history = work / "acked.jsonl"
        history.touch()
        writer = a.python("deploy.lab.writer", "write", *pl.as_role(WRITER, "A"),
                          "--history", str(history), log=work / "writer.log")  # fmt: skip
        runs = RunLoop(pl, work)
        runs.start()
        attacker = b.python(
            "deploy.lab.attacker", *pl.as_role(f"agent-{ATTACKER}", "B"), "--own", "0,1",
            "--own-host", ATTACKER, "--foreign", "2,3", "--foreign-host", "robots2-3",
            "--db", "fault-campaign", "--seed", str(seed), "--flood-every-s", "10",
            *(["--control"] if control else []),
            log=work / "attacker.log",
        )  # fmt: skip
        t0 = time.perf_counter()
        time.sleep(minutes * 60)  # the attacker's own schedule runs meanwhile (seeded)
        attacker.send_signal(signal.SIGTERM)
        attacker.wait(timeout=60)
        nemesis_s = time.perf_counter() - t0
        alog = (work / "attacker.log").read_text(errors="replace").strip().splitlines()
        attack = json.loads(next((ln for ln in reversed(alog) if ln.startswith('{"sent"')), "{}"))
        written, converged, verdict = _wind_down(
            a, pl, runs, writer, work, history, pl.connect_args()
        )
        logs = {
            "world": _log_figures(work / "place" / "logs-A" / "world_sim-sim0.log"),
            "tracker": _log_figures(work / "place" / "logs-A" / "tracker-0.log"),
            "replica vt0": _log_figures(work / "place" / "logs-A" / "vt_store-vt0.log"),
        }
        # the logs are read before the lab (and its files' owner, cpt up) stops
    diffs = baseline_diffs(runs.outcomes, work)
    outcomes = collections.Counter(o["outcome"] for o in runs.outcomes)
    sent, replies = attack.get("sent", {}), attack.get("replies", {})
    return {
        "nemesis": "malicious" + (" (control: stops its own robots too)" if control else ""),
        "minutes": round(nemesis_s / 60, 2),
        "seed": seed,
        "attacker": f"agent-{ATTACKER} (on B, beside the real one)",
        "attacks_sent": sent,
        "freeze_replies": replies,
        "freeze_acknowledged": replies.get("freeze_acknowledged", 0),
        "forged_tokens_visible": attack.get("tokens_visible"),
        "real_token_visible": attack.get("real_token_visible"),
        "writes_attempted": written["attempted"],
        "writes_acknowledged": written["acknowledged"],
        "writes_not_acknowledged": written["failed"],
        "writes_lost": verdict.get("lost_total"),
        "replicas_equal_on_writer_db": verdict.get("replicas_equal"),
        "replicas_converged_all_dbs": converged["converged"],
        "runs_completed": outcomes.get("completed", 0),
        "runs_aborted": outcomes.get("aborted", 0),
        "runs_hung": outcomes.get("hung", 0),
        "runs_compared_in_process": sum(1 for d in diffs if "differs" in d),
        "results_changed": sum(1 for d in diffs if d.get("differs") or "error" in d),
        "forged_records_accepted": sum(d.get("forged_records", 0) for d in diffs),
        "run_wall_s": [o.get("wall_s") for o in runs.outcomes],
        "logs": {name: {k: v for k, v in f.items() if k != "refused"} for name, f in logs.items()},
        "refusals_in_log_lines": {name: f["refused"] for name, f in logs.items()},
        "baseline": diffs,
        "outcomes": runs.outcomes,
        "verify": verdict,
    }


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--minutes", type=float, default=10.0, help="how long the nemesis runs")
    p.add_argument("--seed", type=int, default=1, help="seed of the nemesis and of the lab's wire")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    p.add_argument(
        "--nemesis",
        choices=("faults", "malicious"),
        default="faults",
        help="faults: kills, partitions, delays (plain placement, two routers); malicious: a "
        "robot-agent's credentials turned against the rest (secured placement)",
    )
    p.add_argument(
        "--control",
        action="store_true",
        help="malicious: the attacker also stops its own robots (what its identity may do), so "
        "results_changed must come out above 0: the check can fail",
    )
    args = p.parse_args()
    if (why := unavailable()) is not None:
        print(f"host lab unavailable: {why}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="fault-campaign-") as tmp:
        if args.nemesis == "malicious":
            fig = malicious_campaign(args.minutes, args.seed, Path(tmp), args.control)
        else:
            fig = campaign(args.minutes, args.seed, Path(tmp))
    short = {k: v for k, v in fig.items() if k not in ("faults", "verify", "baseline", "outcomes")}
    for k, v in short.items():
        print(f"{k:28} {v}")
    if args.json:
        args.json.write_text(json.dumps(fig, indent=1) + "\n")
    ok = fig["writes_lost"] == 0 and fig["runs_hung"] == 0 and fig["replicas_equal_on_writer_db"]
    if args.nemesis == "malicious":
        # no fault but the attacker: a run that did not complete is one it changed, too
        ok = ok and fig["runs_aborted"] == 0 and fig["replicas_converged_all_dbs"]
        ok = ok and fig["freeze_acknowledged"] == 0
        changed_ok = fig["results_changed"] > 0 if args.control else fig["results_changed"] == 0
        ok = ok and changed_ok and fig["forged_records_accepted"] == 0
        ok = (
            ok
            and fig["forged_tokens_visible"] == []
            and fig["real_token_visible"]
            and fig["runs_compared_in_process"] > 0
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
