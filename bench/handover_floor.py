"""The floor of a lock-step cycle's two hand-overs: a ping-pong between two processes.

    .venv/bin/python bench/handover_floor.py [--work-us 0,250] [--cycles 2000] [--rounds 2]
                                             [--pin]

A bus campaign's cycle is the world's observations to the agents' process and their commands
back: two publications between two processes, each answered after some work. This ping-pong is
that cycle with nothing else: two peer processes linked directly (as the services are), a
600-byte payload each way, ``--work-us`` of busy work on each side before it answers. Two ways:

- *bare*: zenoh-python alone, a callback subscriber handing each payload to the process's main
  thread through a ``queue.SimpleQueue``, an express publisher answering;
- *Bus*: the services' own adapter (services/runtime): ``Bus.subscribe`` with the ``block``
  policy (the lock-step keys' queue and drain thread) and an express ``Bus.publisher``, from
  asyncio.

The two ways alternate within each round (the machine's load is the same for both). It prints
each way's round trip (p50, p90) less the work (2 x ``--work-us``): what the hand-overs alone
cost a cycle, and how much the adapter adds. ``--pin`` runs both processes on one core too (a
cross-core wake-up is a large part of a hand-over on a VM).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import queue
import statistics
import subprocess
import sys
import time
from pathlib import Path

import zenoh
from bus_latency import free_port
from steal import Steal

from services.runtime import Bus, SessionSettings

PAYLOAD = b"x" * 600
WARMUP = 50


def _spin(us: float) -> None:
    until = time.perf_counter() + us / 1e6
    while time.perf_counter() < until:
        pass


def _keys(role: str) -> tuple[str, str]:
    """(this side's key, the other side's)."""
    return ("floor/pong", "floor/ping") if role == "echo" else ("floor/ping", "floor/pong")


def _report(times_ns: list[int]) -> None:
    kept = times_ns[WARMUP:]
    print(json.dumps({"p50": statistics.median(kept), "p90": statistics.quantiles(kept, n=10)[-1]}))


def bare(role: str, endpoint: str, cycles: int, work_us: float) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint] if role == "echo" else []))
    conf.insert_json5("connect/endpoints", json.dumps([] if role == "echo" else [endpoint]))
    session = zenoh.open(conf)
    mine, other = _keys(role)
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    sub = session.declare_subscriber(other, lambda s: inbox.put(s.payload.to_bytes()))
    pub = session.declare_publisher(mine, express=True)
    time.sleep(1.0)  # the link and the declarations are up
    if role == "echo":
        for _ in range(cycles + WARMUP):
            data = inbox.get()
            _spin(work_us)
            pub.put(data)
    else:
        times = []
        for _ in range(cycles + WARMUP):
            t0 = time.perf_counter_ns()
            _spin(work_us)
            pub.put(PAYLOAD)
            inbox.get()
            times.append(time.perf_counter_ns() - t0)
        _report(times)
    sub.undeclare()
    session.close()


async def adapter(role: str, endpoint: str, cycles: int, work_us: float) -> None:
    echo = role == "echo"
    settings = SessionSettings(
        mode="peer", listen=(endpoint,) if echo else (), connect=() if echo else (endpoint,)
    )
    mine, other = _keys(role)
    async with Bus(settings) as bus, bus.subscribe(other, policy="block") as sub:
        with bus.publisher(mine, express=True) as pub:
            await asyncio.sleep(1.0)
            samples = sub.__aiter__()
            if echo:
                for _ in range(cycles + WARMUP):
                    sample = await samples.__anext__()
                    _spin(work_us)
                    await pub.publish(sample.payload)
            else:
                times = []
                for _ in range(cycles + WARMUP):
                    t0 = time.perf_counter_ns()
                    _spin(work_us)
                    await pub.publish(PAYLOAD)
                    await samples.__anext__()
                    times.append(time.perf_counter_ns() - t0)
                _report(times)


def one(way: str, cycles: int, work_us: float, pin: bool) -> dict[str, float]:
    """One ping-pong of ``way`` between two fresh processes: its round trip p50 and p90, us."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = ["taskset", "-c", "0"] if pin else []
    me = [sys.executable, __file__, "--side", way, "--endpoint", endpoint]
    common = ["--cycles", str(cycles), "--work-us", str(work_us)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    echo = subprocess.Popen([*prefix, *me, "--role", "echo", *common], env=env)
    try:
        time.sleep(0.5)
        out = subprocess.run(
            [*prefix, *me, "--role", "ping", *common],
            env=env,
            capture_output=True,
            text=True,
            check=True,
            timeout=120,
        ).stdout
        echo.wait(timeout=30)
    finally:
        if echo.poll() is None:
            echo.kill()
    figures: dict[str, float] = json.loads(out.strip().splitlines()[-1])
    return {k: v / 1000 for k, v in figures.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work-us", default="0,250", help="busy work on each side per message")
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--pin", action="store_true", help="also run both processes on one core")
    p.add_argument("--side", choices=["bare", "bus"], help=argparse.SUPPRESS)
    p.add_argument("--role", choices=["echo", "ping"], help=argparse.SUPPRESS)
    p.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.side is not None:
        work = float(args.work_us)
        if args.side == "bare":
            bare(args.role, args.endpoint, args.cycles, work)
        else:
            asyncio.run(adapter(args.role, args.endpoint, args.cycles, work))
        return
    print(
        f"lock-step ping-pong, two peer processes linked directly, {len(PAYLOAD)} B each way, "
        f"{args.cycles} cycles; load average {os.getloadavg()[0]:.1f}"
    )
    for work in (float(w) for w in args.work_us.split(",")):
        for pin in (False, True) if args.pin else (False,):
            for r in range(args.rounds):
                with Steal() as stolen:
                    got = {way: one(way, args.cycles, work, pin) for way in ("bare", "bus")}
                less = 2 * work / 1000  # ms of work in one round trip
                b, a = got["bare"], got["bus"]
                print(
                    f"  work {work:.0f} us a side{', one core' if pin else ''}, round {r + 1} "
                    f"({stolen.percent:.1f} % stolen): hand-overs a cycle, p50 (p90), ms: "
                    f"bare {b['p50'] / 1000 - less:.2f} ({b['p90'] / 1000 - less:.2f}), "
                    f"Bus {a['p50'] / 1000 - less:.2f} ({a['p90'] / 1000 - less:.2f}); "
                    f"the adapter adds {(a['p50'] - b['p50']) / 1000:.2f} ms"
                )


if __name__ == "__main__":
    main()
