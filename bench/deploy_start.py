"""A deployment's start and stop, this checkout against another commit, side by side.

    .venv/bin/python bench/deploy_start.py [--against HEAD~1] [--rounds 6]

Each round starts the default deployment (campaign_ratio.py's: one simulator, one agent process,
fresh VT replicas and tracker) once with ``--against``'s code (a detached worktree of it on
``PYTHONPATH``, as ``bench/bus_cuts.py --cuts code`` does) and once with this checkout's, the
sides alternating, and prints for each: the wall time from the start to the deployment's ready
(every service's liveliness token seen), to the simulator's compiled kernels loaded (its
warm-up after its start, which a first run waits for: the later of the two is when a run can
begin at full speed), the stop, each child's first log line and token, and the CPU seconds the
start and the warm-up cost all the deployment's processes together. A bus campaign pays the
start once (``bench/campaign_ratio.py``), every test deployment and ``cpt reproduce`` too.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bus_cuts import side, worktree
from campaign_ratio import deployment, processes_cpu, ready_times
from steal import Steal

from services.experiments.bus_runner import embedded_deployment


def kernels_loaded(logs: Path, timeout_s: float = 20.0) -> float | None:
    """Wait for the simulator's "kernels loaded" line (its warm-up, which a first run waits
    for: services/world_sim/service.py); its time.perf_counter(), or None if none came."""
    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        for log in logs.glob("world_sim-*.log"):
            if '"msg": "kernels loaded"' in log.read_text(errors="replace"):
                return time.perf_counter()
        time.sleep(0.01)
    return None


def one_start(base: Path, pythonpath: str) -> tuple[float, float, float, float, str]:
    """Start, the world's kernels loaded (both from the start), CPU of the start (the
    kernels' load included), stop, the children's times: one fresh deployment."""
    env = {"PYTHONPATH": pythonpath} if pythonpath else {}
    with side(env, base):
        t0, t0_unix = time.perf_counter(), time.time()
        with embedded_deployment("cpt", base / "logs", deployment(base, 1, 1)) as endpoint:
            t1 = time.perf_counter()
            loaded = kernels_loaded(base / "logs")
            tk = (loaded if loaded is not None else float("nan")) - t0
            per = processes_cpu(endpoint)
            cpu = sum(per.values())
            t2 = time.perf_counter()
        t3 = time.perf_counter()
    top = ", ".join(f"{k} {v:.1f}" for k, v in sorted(per.items(), key=lambda kv: -kv[1]))
    times = ready_times(base / "logs", t0_unix)
    return t1 - t0, tk, cpu, t3 - t2, f"{times}\n      CPU-s: {top}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", default="HEAD~1", help="the commit of the 'before' side")
    p.add_argument("--rounds", type=int, default=6)
    args = p.parse_args()
    starts: dict[str, list[float]] = {"before": [], "after": []}
    kernels: dict[str, list[float]] = {"before": [], "after": []}
    cpus: dict[str, list[float]] = {"before": [], "after": []}
    with worktree(args.against) as tree:
        print(
            f"load average {os.getloadavg()[0]:.1f}; before: {args.against}, after: this checkout"
        )
        for r in range(args.rounds):
            sides = ("before", "after") if r % 2 == 0 else ("after", "before")
            with Steal() as stolen:
                lines = []
                for name in sides:
                    base = Path(tempfile.mkdtemp(prefix=f"cpt-bench-start-{name}-"))
                    start, tk, cpu, stop, children = one_start(
                        base, str(tree) if name == "before" else ""
                    )
                    starts[name].append(start)
                    kernels[name].append(max(start, tk))
                    cpus[name].append(cpu)
                    lines.append(
                        f"    {name:6s} start {start:.2f} s, kernels loaded {tk:.2f} s "
                        f"({cpu:.1f} CPU-s), stop {stop:.2f} s;"
                        f" first log line / alive: {children}"
                    )
            print(
                f"  round {r + 1} (load {os.getloadavg()[0]:.1f}, the hypervisor took "
                f"{stolen.percent:.1f} % of the CPU time)"
            )
            print("\n".join(lines))
    b, a = statistics.median(starts["before"]), statistics.median(starts["after"])
    kb, ka = statistics.median(kernels["before"]), statistics.median(kernels["after"])
    cb, ca = statistics.median(cpus["before"]), statistics.median(cpus["after"])
    print(
        f"median start: before {b:.2f} s, after {a:.2f} s ({100 * (a - b) / b:+.0f} %); "
        f"ready for a first run (the later of the start and the kernels' load): before "
        f"{kb:.2f} s, after {ka:.2f} s ({100 * (ka - kb) / kb:+.0f} %); "
        f"CPU of the start: before {cb:.1f} s, after {ca:.1f} s ({100 * (ca - cb) / cb:+.0f} %)"
    )


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        main()
