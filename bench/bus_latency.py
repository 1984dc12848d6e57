"""Bus benchmark: our asyncio adapter against bare zenoh-python, measured in the same run.

    python bench/bus_latency.py [--queries 2000] [--messages 100000] [--size 200] [--repeat 3]

For each topology (through a router process, and peer to peer) and each implementation (bare
zenoh-python calls, and ``services.runtime.Bus``) it measures:

- query round trip: sequential queries, each ``size`` bytes of payload, to a queryable in another
  process that replies the payload; p50 and p99 in microseconds;
- publish/subscribe throughput: ``messages`` puts of ``size`` bytes (blocking congestion control)
  to a subscriber in another process that takes every payload's bytes; messages per second from
  the first to the last one received.

It prints one table and the adapter's overhead as a ratio (adapter / bare for latency, bare /
adapter for throughput; 1.0 = no overhead). Every figure is the median of ``repeat`` runs. The box
is shared: treat the figures as +-25 %.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402  (bench: the one place besides services/runtime that uses it, for the baseline)

from protocol.keys import Keys  # noqa: E402
from services.runtime import Bus, IncomingQuery, SessionSettings  # noqa: E402
from services.runtime.bus import _NO_CONSOLIDATION  # noqa: E402

KEYS = Keys("cptbench")
# One key per implementation, served by one server process, so the two are measured side by
# side (interleaved) under the same machine load.
KEY_Q = {
    "bare": KEYS.diag("bench", "bare", "ping"),
    "adapter": KEYS.diag("bench", "adapter", "ping"),
}
KEY_S = {
    "bare": KEYS.diag("bench", "bare", "flood"),
    "adapter": KEYS.diag("bench", "adapter", "flood"),
}
KEY_QUIT = KEYS.diag("bench", "quit")
END = b"END"
IMPLS = ("bare", "adapter")


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def settings(role: str, topology: str, endpoint: str) -> SessionSettings:
    if topology == "router":
        return SessionSettings(mode="client", connect=(endpoint,), listen=(), root=KEYS.root)
    if role == "server":  # p2p: the server listens, the client connects straight to it
        return SessionSettings(mode="peer", connect=(), listen=(endpoint,), root=KEYS.root)
    return SessionSettings(mode="peer", connect=(endpoint,), listen=(), root=KEYS.root)


# -- the server process: a bare and an adapter queryable + subscriber ---------------------------


class _Rate:
    """Counts one burst (first to last message) and prints it when the END marker arrives."""

    def __init__(self, impl: str) -> None:
        self.impl = impl
        self.count, self.t_first, self.t_last = 0, 0.0, 0.0

    def take(self, data: bytes) -> None:
        if data == END:
            print(
                json.dumps(
                    {"impl": self.impl, "count": self.count, "seconds": self.t_last - self.t_first}
                ),
                flush=True,
            )
            self.count = 0
            return
        now = time.perf_counter()
        if self.count == 0:
            self.t_first = now
        self.t_last = now
        self.count += 1


async def serve(s: SessionSettings) -> None:
    stop = asyncio.Event()
    async with Bus(s) as bus:
        session = bus.session
        # bare zenoh-python: a callback subscriber that takes the bytes, and a channel queryable
        # answered by a plain thread (the official examples' pattern)
        bare_rate = _Rate("bare")
        bare_sub = session.declare_subscriber(
            KEY_S["bare"], lambda sample: bare_rate.take(sample.payload.to_bytes())
        )
        bare_qbl = session.declare_queryable(KEY_Q["bare"])

        def answer_bare() -> None:
            while True:
                try:
                    query = bare_qbl.recv()
                except Exception:  # the session closed: done
                    return
                with query:
                    query.reply(
                        KEY_Q["bare"],
                        query.payload.to_bytes() if query.payload is not None else b"",
                    )

        thread = threading.Thread(target=answer_bare, daemon=True)
        thread.start()

        async def on_query(q: IncomingQuery) -> None:
            q.reply(KEY_Q["adapter"], q.payload or b"")

        async def on_quit(q: IncomingQuery) -> None:
            q.reply(KEY_QUIT, b"bye")
            stop.set()

        async def consume() -> None:
            rate = _Rate("adapter")
            async with bus.subscribe(KEY_S["adapter"], policy="block", maxsize=4096) as sub:
                async for sample in sub:
                    rate.take(sample.payload)

        async with bus.queryable(KEY_Q["adapter"], on_query), bus.queryable(KEY_QUIT, on_quit):
            task = asyncio.create_task(consume())
            print("ready", flush=True)
            await stop.wait()
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        bare_sub.undeclare()
    thread.join(timeout=5)


# -- the client side (this process) --------------------------------------------------------------


def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    ordered = sorted(samples_ns)
    p50 = ordered[len(ordered) // 2] / 1000
    p99 = ordered[min(len(ordered) - 1, int(len(ordered) * 0.99))] / 1000
    return p50, p99


async def client(
    s: SessionSettings, server: subprocess.Popen[str], n_q: int, n_m: int, size: int, repeat: int
) -> dict[str, dict[str, float]]:
    payload = bytes(size)
    rtts: dict[str, list[int]] = {impl: [] for impl in IMPLS}
    rates: dict[str, list[float]] = {impl: [] for impl in IMPLS}
    async with Bus(s) as bus:
        session = bus.session
        for impl in IMPLS:
            await bus.wait_queryables(KEY_Q[impl], timeout_s=10)
            await bus.wait_subscribers(KEY_S[impl], timeout_s=10)
        warm = n_q // 10
        for i in range(warm + n_q):  # interleaved: bare, adapter, bare, adapter, ...
            t0 = time.perf_counter_ns()
            got = [
                r.ok.payload.to_bytes()
                for r in session.get(
                    KEY_Q["bare"], payload=payload, consolidation=_NO_CONSOLIDATION
                )
                if r.ok
            ]
            t1 = time.perf_counter_ns()
            replies = await bus.query(KEY_Q["adapter"], payload=payload, timeout_s=5)
            t2 = time.perf_counter_ns()
            assert got == [payload]
            assert [r.payload for r in replies] == [payload]
            if i >= warm:
                rtts["bare"].append(t1 - t0)
                rtts["adapter"].append(t2 - t1)
        bare_pub = session.declare_publisher(
            KEY_S["bare"], congestion_control=zenoh.CongestionControl.BLOCK
        )
        try:
            with bus.publisher(KEY_S["adapter"]) as pub:
                for _ in range(repeat):  # alternating bursts
                    for _ in range(n_m):
                        bare_pub.put(payload)
                    bare_pub.put(END)
                    rates["bare"].append(await asyncio.to_thread(_read_rate, server, "bare", n_m))
                    for _ in range(n_m):
                        await pub.publish(payload)
                    await pub.publish(END)
                    rates["adapter"].append(
                        await asyncio.to_thread(_read_rate, server, "adapter", n_m)
                    )
        finally:
            bare_pub.undeclare()
        await bus.query(KEY_QUIT, timeout_s=5)
    out: dict[str, dict[str, float]] = {}
    for impl in IMPLS:
        p50, p99 = _percentiles(rtts[impl])
        out[impl] = {"p50_us": p50, "p99_us": p99, "msg_s": statistics.median(rates[impl])}
    return out


def _read_rate(server: subprocess.Popen[str], impl: str, n_m: int) -> float:
    assert server.stdout is not None
    result = json.loads(server.stdout.readline())
    if result["impl"] != impl or result["count"] != n_m:
        raise RuntimeError(f"{impl} subscriber got {result}, expected {n_m} messages")
    return float(result["count"] / result["seconds"]) if result["seconds"] > 0 else float("inf")


def _spawn(args: list[str]) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()
    if first.strip() != "ready":
        proc.kill()
        raise RuntimeError(f"bench process {args} did not start: {first!r}")
    return proc


def _router(endpoint: str) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.runtime.router",
            "--listen",
            endpoint,
            "--root",
            KEYS.root,
            "--id",
            "bench",
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        if b'"msg": "alive"' in line:
            return proc
    raise RuntimeError("bench router did not start")


def measure(
    topology: str, n_q: int, n_m: int, size: int, repeat: int
) -> dict[str, dict[str, float]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = _router(endpoint) if topology == "router" else None
    try:
        server = _spawn([__file__, "--serve", "--topology", topology, "--endpoint", endpoint])
        try:
            return asyncio.run(
                client(settings("client", topology, endpoint), server, n_q, n_m, size, repeat)
            )
        finally:
            try:
                server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
            if server.stdout is not None:
                server.stdout.close()
    finally:
        if router is not None:
            router.terminate()
            router.wait(timeout=10)
            if router.stderr is not None:
                router.stderr.close()


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--queries", type=int, default=2000, help="queries per implementation")
    p.add_argument("--messages", type=int, default=100_000, help="messages per burst")
    p.add_argument("--size", type=int, default=200, help="payload bytes")
    p.add_argument("--repeat", type=int, default=3, help="bursts per implementation (median)")
    p.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    p.add_argument(
        "--topology", choices=["router", "p2p"], default="router", help=argparse.SUPPRESS
    )
    p.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.serve:
        asyncio.run(serve(settings("server", args.topology, args.endpoint)))
        return 0

    print(
        f"bus benchmark: {args.queries} queries of {args.size} B (interleaved bare/adapter), "
        f"pub/sub bursts of {args.messages} x {args.size} B (median of {args.repeat}, alternating)"
    )
    print(
        f"{'topology':8}  {'impl':7}  {'query p50 us':>12}  {'query p99 us':>12}  {'pub/sub msg/s':>13}"
    )
    for topology in ("router", "p2p"):
        figures = measure(topology, args.queries, args.messages, args.size, args.repeat)
        for impl in IMPLS:
            f = figures[impl]
            print(
                f"{topology:8}  {impl:7}  {f['p50_us']:12.0f}  {f['p99_us']:12.0f}  {f['msg_s']:13.0f}",
                flush=True,
            )
        b, a = figures["bare"], figures["adapter"]
        print(
            f"{topology:8}  {'ratio':7}  {a['p50_us'] / b['p50_us']:11.2f}x  {a['p99_us'] / b['p99_us']:11.2f}x  "
            f"{b['msg_s'] / a['msg_s']:12.2f}x   (adapter cost; 1.00 = none, aim <= 1.5)",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
