"""Every performance figure of docs/performance.md, one command.

    .venv/bin/python bench/all.py            # about 20-30 min on the shared 2-core machine
    .venv/bin/python bench/all.py --quick    # shorter runs, rougher figures
    .venv/bin/python bench/all.py --only 1,6 # some items only

Runs, one after the other (never two at once: they would measure each other), the benchmark of
each item of the performance issue and prints its output under a heading, after the machine,
the commit and the load (``/proc/loadavg``, before and after each item: the machine is shared,
so every ratio is measured side by side within one script, never against an older run).

1. bench/cycle_breakdown.py   where a bus cycle's time goes, beside the bare Zenoh round trip
2. bench/campaign_ratio.py    the same campaign over the bus and in process (start included)
3. bench/vt_bench.py          acknowledged writes per second per replica (and read/write latency)
4. bench/fleet_realtime.py    fleets at 2 Hz over 4 agent processes: lateness, drops, cost
5. bench/campaign_ratio.py    two simulators and two agent processes, workers 1-4: runs/s
6. bench/world_bench.py       world physics against pompy at equal puff count
7. bench/cluster_throughput.py  the local pool against a local Dask cluster, workers 1, 2, 4
8. bench/engine_overhead.py   Dask's own cost per task (Ray's: the same script run by hand with
                              an interpreter that has Ray, docs/performance.md section 7)
9. bench/world_overhead.py    the world service's CPU per cycle outside its physics (aim 1 ms)
10. bench/reproduce_wall.py   the README's main job, ``cpt reproduce`` over the bus (aim 5 min)
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from steal import Steal

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent


def items(quick: bool) -> dict[int, tuple[str, list[str]]]:
    return {
        1: (
            "where a bus cycle's time goes",
            ["cycle_breakdown.py", "--pings", "100" if quick else "200"],
        ),
        2: (
            "the bus against in process, same campaign, one worker",
            ["campaign_ratio.py", "--rounds", "1" if quick else "2"],
        ),
        3: ("acknowledged writes per second", ["vt_bench.py", *(["--quick"] if quick else [])]),
        4: (
            "a fleet in real time",
            [
                "fleet_realtime.py",
                "--robots",
                "16,64" if quick else "16,64,256,1024",
                "--sim-s",
                "10" if quick else "20",
            ],
        ),
        5: (
            "campaign throughput across services",
            [
                "campaign_ratio.py",
                "--sims",
                "2",
                "--agents",
                "2",
                "--workers",
                "1,2" if quick else "1,2,3,4",
            ],
        ),
        6: ("world physics against pompy", ["world_bench.py", *(["--quick"] if quick else [])]),
        7: (
            "campaigns on a Dask cluster",
            ["cluster_throughput.py", "--workers", "1,2" if quick else "1,2,4"],
        ),
        8: (
            "the cluster engine's cost per task",
            ["engine_overhead.py", "--engine", "dask", "--tasks", "500" if quick else "2000"],
        ),
        9: (
            "the world service's CPU outside its physics",
            ["world_overhead.py", "--rounds", "1" if quick else "2"],
        ),
        10: ("the README's main job over the bus", ["reproduce_wall.py"]),
    }


def machine() -> str:
    cpu = "?"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    return (
        f"machine: {platform.node()}, {os.cpu_count()} CPUs ({cpu}), Linux {platform.release()}, "
        f"Python {platform.python_version()}; commit {commit or '?'}"
    )


def load() -> str:
    return Path("/proc/loadavg").read_text().split(" ", 3)[:3].__str__()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="1,2,3,4,5,6,7,8,9,10")
    args = ap.parse_args()
    print(machine())
    todo = items(args.quick)
    for n in [int(x) for x in args.only.split(",")]:
        title, argv = todo[n]
        print(f"\n== {n}. {title}: bench/{' '.join(argv)}   (load before: {load()})", flush=True)
        t0 = time.perf_counter()
        with Steal() as stolen:
            subprocess.run([sys.executable, str(BENCH / argv[0]), *argv[1:]], cwd=REPO, check=False)
        print(
            f"   ({time.perf_counter() - t0:.0f} s; load after: {load()}; the hypervisor took "
            f"{stolen.percent:.1f} % of the CPU time)",
            flush=True,
        )


if __name__ == "__main__":
    main()
