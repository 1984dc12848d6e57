"""sr through the ROS 2 loop (real time) beside the lock-step simulator's, on the same seeds.

    .venv/bin/python bench/ros2_lab_sr.py [--methods bus,rbus,vtf,cvtf --runs 10 --seed 0]
                                          [--time-limit-s 600] [--lanes 10] [--json FILE]

A deployment without a world simulator (``cpt up`` on a free port: router, VT store replicas,
tracker, robot agents) and, per run, a fresh emulated fleet (``services.ros2.fleet``, seeded
with the run's seed, so its plume is the lock-step world's of that seed) with a fresh lab
bridge (``services.ros2.lab_bridge``); the run goes to that bridge by name, real time. ``--lanes N`` runs N such loops side by
side, each fleet under its own namespace and each bridge its own simulator.
The same request, lock-step, runs in process (``services.experiments.inproc``). Per method it
prints sr = successes / (successes + failures) over the runs' Track-Outs, both ways. The loop's
robots see their poses exactly (the fleet publishes ground truth), the lock-step world's through
its noisy camera; and a real-time run lasts its time limit in wall time.
"""

from __future__ import annotations

import argparse
import json
import queue
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from deploy.deployment import DEFAULT_FILE
from protocol.messages import RunRequest
from services.experiments import inproc
from services.experiments.bus_runner import BusRunner, embedded_deployment
from services.runtime.settings import SessionSettings

START_GAP_S = 5.0  # the first lanes start this far apart: ten fleets spinning up at once
# (each a plume spin-up) load two cores past what real time allows


UP_TIMEOUT_S = 180.0


def wait_for_lines(logs: list[Path], marks: tuple[str, ...], timeout_s: float) -> None:
    """Until each log holds its mark (a service's "up" line), or TimeoutError."""
    deadline = time.monotonic() + timeout_s
    while not all(
        m in log.read_text("utf-8", "replace") for log, m in zip(logs, marks, strict=True)
    ):
        if time.monotonic() > deadline:
            raise TimeoutError(f"not up within {timeout_s:.0f} s: {[str(x) for x in logs]}")
        time.sleep(0.25)


def deployment(base: Path) -> Path:
    """The default deployment without the world simulator, the viewer and the gateway."""
    text = DEFAULT_FILE.read_text()
    keep = []
    for block in text.split("\n[services."):
        name = block.split("]", 1)[0]
        if name in ("world_sim", "viewer", "ros2_gateway"):
            continue
        keep.append(block)
    path = base / "lab-deployment.toml"
    path.write_text("\n[services.".join(keep))
    return path


def sr_of(outcomes: list[str]) -> tuple[int, int]:
    return sum(1 for o in outcomes if o == "success"), sum(1 for o in outcomes if o == "failure")


ends: dict[tuple[str, int], str] = {}  # each loop run's end: reason and cycle


def loop_run(
    base: Path, runner: BusRunner, endpoint: str, lane: int, method: str, seed: int, limit_s: float
) -> list[str]:
    """One real-time run through the loop, on lane ``lane``: its own fleet under the namespace
    ``/cpt/lane<lane>`` and its own lab bridge, simulator ``lane<lane>``, so that lanes run side
    by side without sharing a topic or a simulator."""
    sim, namespace = f"lane{lane}", f"/cpt/lane{lane}"
    lab = base / f"lab-{method}-{seed}.toml"
    fleet = ["--field", "S", "--seed", str(seed), "--robots", "4", "--namespace", namespace]
    py = sys.executable
    write = [py, "-m", "services.ros2.fleet", *fleet, "--write-lab", str(lab), "--lab-sim", sim]
    subprocess.run(write, check=True)
    bus = ["--connect", endpoint]
    logs = [base / f"lane{lane}-{seed}-{method}-{name}.log" for name in ("fleet", "bridge")]
    procs = [
        subprocess.Popen(
            [py, "-m", "services.ros2.fleet", *bus, "--id", f"f{lane}", *fleet],
            stderr=logs[0].open("wb"),
        ),
        subprocess.Popen(
            [py, "-m", "services.ros2.lab_bridge", *bus, "--lab", str(lab)],
            stderr=logs[1].open("wb"),
        ),
    ]
    try:
        # Both up (the fleet's plume spun up: its poses flow), then two pose periods for the
        # bridge to hold a pose of every robot: a run started before would drop them all.
        wait_for_lines(logs, ('"fleet up"', '"lab bridge up"'), UP_TIMEOUT_S)
        time.sleep(1.0)
        req = RunRequest(
            run=f"lab-{method}-{seed}-{time.time_ns()}",
            field="S",
            method=method,
            seed=seed,
            time_limit_s=limit_s,
            clock="realtime",
        )
        result = runner.run_one(req, sim=sim)
        ends[(method, seed)] = f"{result.ended.reason} at k={result.ended.k}"
        return [t.outcome for t in result.trackouts]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)


def lockstep_run(method: str, seed: int, limit_s: float) -> list[str]:
    req = RunRequest(run=f"ls{seed}", field="S", method=method, seed=seed, time_limit_s=limit_s)
    return [t.outcome for t in inproc.run(req).trackouts]


def pct(outcomes: list[str]) -> str:
    s, f = sr_of(outcomes)
    return f"{s}/{s + f} = {100 * s / max(s + f, 1):.1f} %"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", default="bus,rbus,vtf,cvtf")
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--only", default=None, help="comma list of method:seed units to run (a rerun of some)"
    )
    p.add_argument("--time-limit-s", type=float, default=600.0)
    p.add_argument(
        "--lanes", type=int, default=1, help="real-time runs side by side, each with its own fleet"
    )
    p.add_argument("--json", type=Path, default=None, help="also write each run's outcomes here")
    p.add_argument(
        "--from-json",
        type=Path,
        nargs="+",
        default=None,
        metavar="FILE",
        help="no runs: summarise these --json files (a later file's units replace an earlier's)",
    )
    args = p.parse_args()
    if args.from_json:
        merged: dict[tuple[str, int], dict[str, Any]] = {}
        for path in args.from_json:
            for row in json.loads(path.read_text()):
                merged[(row["method"], row["seed"])] = row
        summarise(list(merged.values()), args.time_limit_s)
        return
    units = [(m, args.seed + i) for m in args.methods.split(",") for i in range(args.runs)]
    if args.only:
        units = [(m, int(s)) for m, s in (u.split(":") for u in args.only.split(","))]
    loop: dict[tuple[str, int], list[str]] = {}
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        with (
            embedded_deployment("cpt", base / "logs", deployment(base)) as endpoint,
            BusRunner(
                SessionSettings(mode="client", connect=(endpoint,), listen=(), root="cpt")
            ) as runner,
        ):
            lanes: queue.Queue[int] = queue.Queue()
            for lane in range(args.lanes):
                lanes.put(lane)

            def one(unit: tuple[str, int]) -> None:
                lane = lanes.get()
                time.sleep(lane * START_GAP_S * (len(loop) < args.lanes))
                try:
                    out = loop_run(base, runner, endpoint, lane, *unit, args.time_limit_s)
                except Exception as exc:
                    print(f"  {unit[0]:5s} seed {unit[1]}: failed: {exc!r}", flush=True)
                    raise
                finally:
                    lanes.put(lane)
                loop[unit] = out
                print(
                    f"  {unit[0]:5s} seed {unit[1]}: loop {pct(out)}, {ends[unit]} "
                    f"({len(loop)}/{len(units)}, {time.monotonic() - t0:.0f} s)",
                    flush=True,
                )

            with ThreadPoolExecutor(args.lanes) as pool:
                list(pool.map(one, units))
    lock = {u: lockstep_run(*u, args.time_limit_s) for u in units}
    rows = [
        {
            "method": m,
            "seed": s,
            "loop": loop[(m, s)],
            "loop_end": ends[(m, s)],
            "lockstep": lock[(m, s)],
        }
        for m, s in units
    ]
    summarise(rows, args.time_limit_s)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


def summarise(rows: list[dict[str, Any]], limit_s: float) -> None:
    """Per method: both sr's over the runs' Track-Outs, and the loop's minus the lock-step's
    with a 95 % interval from resampling the seeds (paired: a seed's two runs stay together)."""
    rng = np.random.default_rng(0)
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        # per seed: (loop successes, loop decided, lock-step successes, lock-step decided)
        per = np.array([[*sr_of(r["loop"]), *sr_of(r["lockstep"])] for r in mine], float)
        per[:, 1] += per[:, 0]
        per[:, 3] += per[:, 2]

        def diff(t: np.ndarray) -> float:
            return float(t[0] / max(t[1], 1) - t[2] / max(t[3], 1))

        boot = [diff(per[rng.integers(0, len(per), len(per))].sum(0)) for _ in range(4000)]
        lo, hi = np.percentile(boot, [2.5, 97.5])
        lo_sr = [o for r in mine for o in r["loop"]]
        ls_sr = [o for r in mine for o in r["lockstep"]]
        print(
            f"S {method:5s} runs {len(mine)} x {limit_s:.0f} s: loop sr {pct(lo_sr)}, "
            f"lock-step sr {pct(ls_sr)}; loop - lock-step "
            f"{100 * diff(per.sum(0)):+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}]",
            flush=True,
        )


if __name__ == "__main__":
    main()
