"""The world service's CPU per cycle outside its physics: the aim of at most 1 ms.

    .venv/bin/python bench/world_overhead.py [--fields M,S --methods bus,cvtf --runs 3 --rounds 2]

Each round runs the same campaign twice, back to back, one worker:

- in process, with the world's physics timed where it runs: ``World.reset_sensed`` (the plume's
  spin-up) and ``World.step_sensed`` (a cycle's sub-steps, its air included, sensing and the
  messages' values; ``World.prepare`` too, where it moves the air ahead), by this thread's CPU
  clock; the number of steps is the campaign's cycle count;
- over the bus (a fresh default deployment, as bench/campaign_ratio.py starts it), with the world
  service's CPU read from /proc before and after the campaign.

The world service's CPU per cycle less the physics per cycle is what the service spends outside
its physics: decoding command batches, encoding and publishing observations and truth frames,
the barrier's timers, the hand-overs and zenoh's own threads. The service's CPU is also split
by the threads alive at the campaign's end (/proc/<pid>/task): the main thread runs the event
loop, the others are zenoh's runtime (Rust, named by role) and the subscriptions' bridges. Each
run's cycles (and its physics) run in a thread of the run's own (services/world_sim/run.py),
gone when the run ends: what the listed threads do not hold is theirs. Both sides run the same
requests, so their cells must be identical (checked), and the same cycles.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import os
import re
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from campaign_ratio import campaign, cells, deployment, processes_cpu
from profile_bus import service_pids
from steal import Steal

from services.experiments.bus_runner import embedded_deployment
from services.world_sim.world import World

AIM_MS = 1.0


@contextlib.contextmanager
def timed_physics() -> Iterator[dict[str, float]]:
    """Time World's reset, air and step by the calling thread's CPU clock while the block runs."""
    acc = {"cpu_s": 0.0, "steps": 0.0}
    originals = {name: getattr(World, name) for name in ("reset_sensed", "prepare", "step_sensed")}

    def wrap(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(self: World, *args: Any, **kwargs: Any) -> Any:
            t0 = time.thread_time()
            try:
                return fn(self, *args, **kwargs)
            finally:
                acc["cpu_s"] += time.thread_time() - t0
                acc["steps"] += name == "step_sensed"

        return timed

    for name, fn in originals.items():
        setattr(World, name, wrap(name, fn))
    try:
        yield acc
    finally:
        for name, fn in originals.items():
            setattr(World, name, fn)


def world_cpu(cpu: dict[str, float]) -> float:
    return sum(v for k, v in cpu.items() if k.startswith("world_sim/"))


def world_threads(endpoint: str) -> dict[str, float]:
    """CPU seconds so far of each thread of the deployment's world service, by thread name
    (digits folded: zenoh's runtime threads are named by role and number); the main thread,
    where the event loop and the physics run, is "main"."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = collections.defaultdict(float)
    for module, pid in service_pids(endpoint).values():
        if module != "world_sim":
            continue
        for task in Path(f"/proc/{pid}/task").iterdir():
            try:
                comm = (task / "comm").read_text().strip()
                stat = (task / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            name = "main" if task.name == str(pid) else re.sub(r"[0-9]+", "N", comm)
            out[name] += (int(stat[11]) + int(stat[12])) / tick
    return dict(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fields", default="M,S")
    p.add_argument("--methods", default="bus,cvtf")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    args.sims, args.agents = 1, 1
    print(f"campaign: fields {args.fields}, methods {args.methods}, {args.runs} runs each")
    outside = []
    for r in range(args.rounds):
        base = Path(tempfile.mkdtemp(prefix="cpt-bench-world-"))
        with timed_physics() as phys:
            campaign(base / "inproc", "inproc", args, 1, None)
        with (
            Steal() as stolen,
            embedded_deployment("cpt", base / "logs", deployment(base, 1, 1)) as endpoint,
        ):
            before, threads0 = world_cpu(processes_cpu(endpoint)), world_threads(endpoint)
            campaign(base / "zenoh", "zenoh", args, 1, endpoint)
            after, threads1 = world_cpu(processes_cpu(endpoint)), world_threads(endpoint)
        same = cells(base / "inproc") == cells(base / "zenoh")
        steps = phys["steps"]
        bus_ms = (after - before) / steps * 1e3
        phys_ms = phys["cpu_s"] / steps * 1e3
        outside.append(bus_ms - phys_ms)
        print(
            f"  round {r + 1}: {steps:.0f} cycles; world service {bus_ms:.2f} ms of CPU per cycle "
            f"over the bus, its physics {phys_ms:.2f} ms (in process, same runs): outside "
            f"physics {bus_ms - phys_ms:.2f} ms per cycle; cells identical: {same}; the "
            f"hypervisor took {stolen.percent:.1f} % of the CPU time over the bus"
        )
        per = {k: (v - threads0.get(k, 0.0)) / steps * 1e3 for k, v in threads1.items()}
        print(
            "    the world service's threads, ms of CPU per cycle: "
            + ", ".join(f"{k} {v:.2f}" for k, v in sorted(per.items(), key=lambda kv: -kv[1]))
        )
    med = statistics.median(outside)
    verdict = "met" if med <= AIM_MS else "missed"
    print(f"  median outside physics {med:.2f} ms per cycle (aim <= {AIM_MS:.0f} ms): {verdict}")


if __name__ == "__main__":
    main()
