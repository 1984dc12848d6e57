"""What the ROS 2 gateway costs a deployment, unwatched and watched (docs/ros2.md).

    .venv/bin/python bench/ros2_gateway_cost.py [--fields S --methods bus --runs 2]

Starts the default deployment (``cpt up`` on a free port: the gateway is one of its services),
runs the same small lock-step campaign twice through it, first with nobody subscribed to any
ROS 2 topic, then with a plain Zenoh subscriber on every ROS 2 key of the domain (``0/**``) in
this process, and prints each process's CPU seconds over each campaign and the gateway's share
of the deployment's CPU. Unwatched, the gateway holds only its declarations and the run
announcements; the budget it is held to is 2 % of the deployment's CPU.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import tempfile
import threading
import time
from pathlib import Path

from campaign_ratio import campaign, processes_cpu

from services.experiments.bus_runner import embedded_deployment
from services.runtime import Bus, SessionSettings


def measured(base: Path, name: str, args: argparse.Namespace, endpoint: str) -> dict[str, float]:
    before = processes_cpu(endpoint)
    wall = campaign(base / name, "zenoh", args, 1, endpoint)
    after = processes_cpu(endpoint)
    delta = {k: v - before.get(k, 0.0) for k, v in after.items()}
    total = sum(delta.values())
    gw = sum(v for k, v in delta.items() if k.startswith("ros2/"))
    share = 100.0 * gw / total if total else 0.0
    rows = ", ".join(f"{k} {v:.2f}" for k, v in sorted(delta.items(), key=lambda kv: -kv[1]))
    print(f"{name}: campaign {wall:.1f} s wall; CPU s per process: {rows}")
    print(f"{name}: gateway {gw:.2f} of {total:.2f} CPU s = {share:.2f} %", flush=True)
    return delta


def watcher(endpoint: str, stop: threading.Event, counts: list[int]) -> None:
    async def run() -> None:
        settings = SessionSettings(mode="client", connect=(endpoint,), listen=())
        async with (
            Bus(settings) as bus,
            bus.subscribe("0/**", policy="drop_oldest", maxsize=4096) as sub,
        ):
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    await sub.get(timeout_s=0.2)
                    counts[0] += 1

    asyncio.run(run())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fields", default="S")
    p.add_argument("--methods", default="bus")
    p.add_argument("--runs", type=int, default=2)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        with embedded_deployment("cpt", base / "logs") as endpoint:
            measured(base, "unwatched", args, endpoint)
            stop, counts = threading.Event(), [0]
            t = threading.Thread(target=watcher, args=(endpoint, stop, counts), daemon=True)
            t.start()
            time.sleep(2.0)  # the subscriber declared, the gateway woken
            measured(base, "watched", args, endpoint)
            stop.set()
            t.join(10.0)
            print(f"watched: the subscriber received {counts[0]} ROS 2 samples")


if __name__ == "__main__":
    main()
