"""sr through the ROS 2 loop (real time) beside the lock-step simulator's, on the same seeds.

    .venv/bin/python bench/ros2_lab_sr.py [--methods bus,rbus,vtf,cvtf --runs 10 --seed 0]
                                          [--time-limit-s 600]

A deployment without a world simulator (``cpt up`` on a free port: router, VT store replicas,
tracker, robot agents) and, per run, a fresh emulated fleet (``services.ros2.fleet``, seeded
with the run's seed, so its plume is the lock-step world's of that seed) with a fresh lab
bridge (``services.ros2.lab_bridge``); the run goes through ``cpt run --set clock=realtime``.
The same request, lock-step, runs in process (``services.experiments.inproc``). Per method it
prints sr = successes / (successes + failures) over the runs' Track-Outs, both ways. The loop's
robots see their poses exactly (the fleet publishes ground truth), the lock-step world's through
its noisy camera; and a real-time run lasts its time limit in wall time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from deploy.deployment import DEFAULT_FILE
from protocol.messages import RunRequest
from services.experiments import inproc
from services.experiments.bus_runner import embedded_deployment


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


def loop_run(base: Path, endpoint: str, method: str, seed: int, limit_s: float) -> list[str]:
    lab = base / f"lab-{method}-{seed}.toml"
    fleet = ["--field", "S", "--seed", str(seed), "--robots", "4"]
    py = sys.executable
    subprocess.run([py, "-m", "services.ros2.fleet", *fleet, "--write-lab", str(lab)], check=True)
    bus = ["--connect", endpoint]
    procs = [
        subprocess.Popen(
            [py, "-m", "services.ros2.fleet", *bus, "--id", f"f{seed}", *fleet],
            stderr=subprocess.DEVNULL,
        ),
        subprocess.Popen(
            [py, "-m", "services.ros2.lab_bridge", *bus, "--lab", str(lab)],
            stderr=subprocess.DEVNULL,
        ),
    ]
    try:
        time.sleep(8.0)  # the fleet's plume spins up; both declare their topics
        out = base / f"out-{method}-{seed}"
        cmd = [py, "-m", "deploy", "run", "--field", "S", "--method", method, "--seed", str(seed)]
        cmd += ["--set", "clock=realtime", "--set", f"time_limit_s={limit_s}", *bus]
        cmd += ["--out", str(out), "--no-progress", "--name", f"lab{seed}"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        data = json.loads((out / "run.json").read_text())
        return [t["outcome"] for t in data["trackouts"]]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)


def lockstep_run(method: str, seed: int, limit_s: float) -> list[str]:
    req = RunRequest(run=f"ls{seed}", field="S", method=method, seed=seed, time_limit_s=limit_s)
    return [t.outcome for t in inproc.run(req).trackouts]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", default="bus,rbus,vtf,cvtf")
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit-s", type=float, default=600.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        with embedded_deployment("cpt", base / "logs", deployment(base)) as endpoint:
            for method in args.methods.split(","):
                loop: list[str] = []
                lock: list[str] = []
                for i in range(args.runs):
                    seed = args.seed + i
                    loop += loop_run(base, endpoint, method, seed, args.time_limit_s)
                    lock += lockstep_run(method, seed, args.time_limit_s)
                (ls, lf), (ks, kf) = sr_of(loop), sr_of(lock)
                print(
                    f"S {method:5s} runs {args.runs} x {args.time_limit_s:.0f} s: "
                    f"loop sr {ls}/{ls + lf} = {100 * ls / max(ls + lf, 1):.1f} %, "
                    f"lock-step sr {ks}/{ks + kf} = {100 * ks / max(ks + kf, 1):.1f} %",
                    flush=True,
                )


if __name__ == "__main__":
    main()
