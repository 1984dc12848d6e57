"""VT store benchmark: prints figures (no assertions). ``.venv/bin/python bench/vt_bench.py``.

In process: the cost of a near-query (r = d_th = 0.45 m) at N = 200, 10,000 and 100,000 VTs spread
over the 7 x 5 m arena, and a replica's own CPU per write without the bus, one ``VtWrite`` each
and in batches. Over the bus (a router and three replica processes on loopback, plus the
runtime's echo service for the bare Zenoh query round trip, all measured in the same run):

- p50/p99 of a near-query and of an acknowledged write batch (1 insert + 50 deltas, acked by all 3);
- acknowledged writes per second: FLOOD_PROCS writer processes, each one shared ``BusStore`` for
  FLOOD_TASKS robots (as an agent process), every robot one write (1 insert + 2 deltas)
  outstanding; three replicas at k = 2 and one replica alone, on the batch path beside the
  older pub/sub and query paths, with the CPU per write of the replica, the writers and the
  router;
- the time a restarted replica takes to converge (same digest) after missing those writes.

``--quick`` shrinks the counts (a smoke run).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from services.runtime import Bus, SessionSettings  # noqa: E402
from services.vt_store import Delta, InprocStore, Insert, WriteBatch, vt_id  # noqa: E402
from services.vt_store.bus_client import BusStore, WriteMode  # noqa: E402

D_TH_M = 0.45
FLOOD_PROCS = 3  # writer processes
FLOOD_TASKS = 16  # concurrent writes in each
FLOOD_CAPACITY = 40_000  # the flood's database keeps every VT: a restart must fetch them all


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def fmt_us(xs: list[float]) -> str:
    return f"p50 {pct(xs, 50) * 1e6:8.0f} us   p99 {pct(xs, 99) * 1e6:8.0f} us   (n={len(xs)})"


# -- in process ---------------------------------------------------------------------------------
def inproc(n_queries: int) -> None:
    print("in process: near-query, r = 0.45 m, VTs uniform over 7 x 5 m")
    rng = np.random.default_rng(1)
    for n in (200, 10_000, 100_000):
        store = InprocStore(capacity=n)
        xs = rng.uniform(0, 7, n)
        ys = rng.uniform(0, 5, n)
        t0 = time.perf_counter()
        for i in range(n):
            k, robot = divmod(i, 4)
            ins = Insert(vt_id(k, robot, f"r{robot}"), xs[i], ys[i], xs[i] + 0.2, ys[i], 1.0)
            store.write("b", WriteBatch(k=k, actor=f"r{robot}", inserts=[ins]))
        fill_s = time.perf_counter() - t0
        kq = n // 4 + 1
        store.near("b", 3.5, 2.5, D_TH_M, k=kq)  # folds the held records once
        qx = rng.uniform(0, 7, n_queries)
        qy = rng.uniform(0, 5, n_queries)
        times, found = [], 0
        for i in range(n_queries):
            t = time.perf_counter()
            found += len(store.near("b", qx[i], qy[i], D_TH_M, k=kq))
            times.append(time.perf_counter() - t)
        print(
            f"  N = {n:>7,}: {fmt_us(times)}   mean {np.mean(times) * 1e6:7.0f} us, "
            f"{found / n_queries:6.1f} VTs returned; insert {fill_s / n * 1e6:.1f} us/VT"
        )


def replica_core(actors: int = 48, per_actor: int = 100, writers: int = 3) -> None:
    """A replica's own work per write, without the bus, both ways a write arrives:

    - one ``VtWrite`` per write (the query and ops paths): decode each, apply, commit the group to
      the WAL (one transaction per ``actors`` writes, as a flood's groups come), encode one
      ``VtAck`` per write;
    - ``VtWriteBatch``es (the batch path): ``writers`` batches of ``actors / writers`` writes
      each (one per writer process) committed together by ``Replica.group.commit_batches``, which
      decodes each batch once and encodes one ``VtAcks`` per batch.

    The rest of a write's cost over the bus is Zenoh and the bridge."""
    import types

    from protocol import decode, encode
    from protocol.keys import Keys
    from protocol.vt import VtAck, VtWrite
    from services.vt_store.ledger import Ledger
    from services.vt_store.persist import Persistence
    from services.vt_store.replica import Replica, Write
    from services.vt_store.wire import batch_payload, op_wire, write_message

    keys = Keys("cpt")
    ledger = Ledger()
    singles: list[bytes] = []
    groups: list[list[tuple[str, bytes]]] = []
    per_writer = actors // writers
    for k in range(per_actor):
        ops: list[list[dict[str, object]]] = [[] for _ in range(writers)]
        for a in range(actors):
            actor = f"a{a}"
            vid = vt_id(k, a, actor)
            prev = vt_id(k - 1, a, actor) if k else vid
            batch = WriteBatch(
                k=k,
                actor=actor,
                inserts=[Insert(vid, 1.0, 2.0, 1.2, 2.0, 1.0)],
                deltas=[Delta(prev, 0.5), Delta(vid, 0.1)],
            )
            rec = ledger.records("core", batch)
            singles.append(encode(write_message(rec, 40_000)))
            ops[a // per_writer].append(op_wire(rec))
        groups.append(
            [
                (keys.vt_batch("core", f"w{w}"), batch_payload("core", f"w{w}", 40_000, ops[w]))
                for w in range(writers)
            ]
        )
    shell = types.SimpleNamespace(keys=keys)  # the replica needs only its keys here

    def fresh(tmp: str, name: str) -> Replica:
        return Replica("r0", shell, Persistence(Path(tmp) / name))  # type: ignore[arg-type]

    with tempfile.TemporaryDirectory(prefix="vt_core") as tmp:
        rep = fresh(tmp, "single.sqlite")
        c0 = time.process_time()
        for g in range(0, len(singles), actors):
            msgs = [decode(p, [VtWrite]) for p in singles[g : g + actors]]
            rep.group.commit([Write.of(m) for m in msgs])
            for m in msgs:
                encode(VtAck(db=m.db, replica="r0", actor=m.actor, seq=m.seq))
        single = (time.process_time() - c0) / len(singles)
        rep.persistence.close()
        rep = fresh(tmp, "batch.sqlite")
        c0 = time.process_time()
        for group in groups:
            rep.group.commit_batches(group)
        batched = (time.process_time() - c0) / len(singles)
        rep.persistence.close()
    print("replica core per write, no bus (CPU of this process):")
    print(
        f"  one VtWrite each (decode, apply, WAL commit per {actors}, one ack each): "
        f"{single * 1e6:5.0f} us -> at most {1 / single:7,.0f} writes/s on one core"
    )
    print(
        f"  batches ({writers} x {per_writer} writes, one commit, one VtAcks per batch):"
        f"    {batched * 1e6:5.0f} us -> at most {1 / batched:7,.0f} writes/s on one core"
    )


# -- processes ----------------------------------------------------------------------------------
def cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Proc:
    def __init__(self, *args: str) -> None:
        self.args = args
        self.p = subprocess.Popen(
            [sys.executable, "-m", *args],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        self.alive = threading.Event()
        self.t_alive = 0.0
        self.lines: list[bytes] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stderr is not None
        for line in iter(self.p.stderr.readline, b""):
            self.lines.append(line)
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if rec.get("msg") == "alive":
                self.t_alive = time.perf_counter()
                self.alive.set()

    def wait_alive(self, timeout_s: float = 20.0) -> None:
        if not self.alive.wait(timeout_s):
            raise RuntimeError(f"{' '.join(self.args)} did not come alive in {timeout_s} s")

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.p.poll() is None:
            self.p.send_signal(sig)
        self.p.wait(timeout=15)


def replica(rid: str, ep: str, data: Path) -> Proc:
    return Proc(
        "services.vt_store",
        "--replica-id",
        rid,
        "--connect",
        ep,
        "--data",
        str(data / f"{rid}.sqlite"),
        "--log-level",
        "INFO",
        *os.environ.get("VT_BENCH_REPLICA_ARGS", "").split(),
    )


async def bus_figures(ep: str, data: Path, procs: dict[str, Proc], n: int, n_flood: int) -> None:
    settings = SessionSettings(mode="peer", connect=(ep,), listen=("tcp/127.0.0.1:0",))
    async with Bus(settings) as bus, BusStore(bus, timeout_s=5.0, wait_s=30.0) as store:
        await store.wait_replicas(3)
        ping = bus.keys.echo_ping("vtbench")
        await bus.wait_queryables(ping, timeout_s=10)
        rng = np.random.default_rng(2)

        # Setup: N = 200 VTs, then the measured loops.
        for k in range(50):
            for robot in range(4):
                x, y = rng.uniform(0, 7), rng.uniform(0, 5)
                ins = Insert(vt_id(k, robot, f"r{robot}"), x, y, x + 0.2, y, 1.0)
                await store.write("bench", WriteBatch(k=k, actor=f"r{robot}", inserts=[ins]))
        ids = [vt_id(k, r, f"r{r}") for k in range(50) for r in range(4)]
        for _ in range(50):  # warm-up
            await bus.query(ping, payload=b"x" * 64)
            await store.near("bench", 3.5, 2.5, D_TH_M, k=50)

        bare, near, write = [], [], []
        echo_cpu0 = cpu_s(procs["echo"].p.pid)
        for _ in range(n):
            t = time.perf_counter()
            await bus.query(ping, payload=b"x" * 64)
            bare.append(time.perf_counter() - t)
            t = time.perf_counter()
            await store.near("bench", rng.uniform(0, 7), rng.uniform(0, 5), D_TH_M, k=50)
            near.append(time.perf_counter() - t)
        echo_cpu = (cpu_s(procs["echo"].p.pid) - echo_cpu0) / n
        for i in range(n):
            k = 50 + i
            x, y = rng.uniform(0, 7), rng.uniform(0, 5)
            ins = Insert(vt_id(k, 0, "r0"), x, y, x + 0.2, y, 1.0)
            deltas = [Delta(ids[int(j)], 0.01) for j in rng.integers(0, len(ids), 50)]
            t = time.perf_counter()
            await store.write("bench", WriteBatch(k=k, actor="r0", inserts=[ins], deltas=deltas))
            write.append(time.perf_counter() - t)
        print("over the bus (router + 3 replicas + echo, loopback, one client session):")
        print(
            f"  bare query round trip (echo) : {fmt_us(bare)}   "
            f"echo CPU {echo_cpu * 1e6:.0f} us/query"
        )
        print(
            f"  near-query (N = 200, r=0.45) : {fmt_us(near)}   {pct(near, 50) / pct(bare, 50):.2f}x bare p50"
        )
        print(f"  write 1 insert + 50 deltas   : {fmt_us(write)}   acked by 3 replicas")

        print(
            f"acknowledged writes/s: {FLOOD_PROCS} writer processes x {FLOOD_TASKS} robots, one "
            "shared client per process (as an agent process), each robot one write outstanding,"
            " writes of 1 insert + 2 deltas"
        )
        # Three replicas, a write acknowledged once 2 of them have it in their WAL (k = 2).
        for writes, count in (("pubsub", n_flood), ("batch", 2 * n_flood)):
            await flood(
                procs, ep, f"flood3-{writes}", count, writes, 2, f"three replicas, k=2, {writes}"
            )

        # One replica alone: stop the other two, flood it from several writer processes.
        procs["r1"].stop(signal.SIGKILL)
        procs["r2"].stop(signal.SIGKILL)
        await store.wait_until(lambda live: live == ["r0"], timeout_s=10, what="r1, r2 leaving")
        total = 0
        modes: tuple[tuple[WriteMode, int], ...] = (
            ("query", n_flood // 3),
            ("pubsub", n_flood),
            ("batch", 2 * n_flood),
        )
        for writes, count in modes:
            total += await flood(
                procs, ep, f"flood-{writes}", count, writes, None, f"one replica, {writes}"
            )

        # Restart r1: it missed all of the flood.
        t_start = time.perf_counter()
        procs["r1"] = replica("r1", ep, data)
        target = {s.db: s.digest for s in await store.stats("*", "r0")}
        await store.wait_until(lambda live: "r1" in live, timeout_s=120, what="r1 caught up")
        async with asyncio.timeout(120):
            while True:  # poll r1's answers: every database's digest equal to r0's
                got = {s.db: s.digest for s in await store.stats("*", "r1") if s.caught_up}
                if got == target:
                    break
                await asyncio.sleep(0.005)
        t_conv = time.perf_counter()
        procs["r1"].wait_alive()
        if os.environ.get("VT_BENCH_DEBUG"):
            print(b"".join(x for x in procs["r1"].lines if b"bad query" not in x).decode()[-6000:])
        print(
            f"  restarted replica after missing {total:,} writes: caught up (token) "
            f"{procs['r1'].t_alive - t_start:.2f} s, same digest {t_conv - t_start:.2f} s after "
            f"the process was started (includes Python start-up and imports)"
        )


async def flood(
    procs: dict[str, Proc],
    ep: str,
    db: str,
    count: int,
    writes: WriteMode,
    acks: int | None,
    label: str,
) -> int:
    """``count`` write batches from FLOOD_PROCS writer processes; prints the acked rate."""
    per_proc = count // FLOOD_PROCS
    cpu0 = cpu_s(procs["r0"].p.pid)
    router0 = cpu_s(procs["router"].p.pid)
    t0 = time.perf_counter()
    extra = ["--acks", str(acks)] if acks is not None else []
    writers = [
        await asyncio.create_subprocess_exec(
            sys.executable,
            __file__,
            "--writer",
            str(i),
            "--connect",
            ep,
            "--count",
            str(per_proc),
            "--db",
            db,
            "--writes",
            writes,
            *extra,
            cwd=REPO,
            stdout=asyncio.subprocess.PIPE,
        )
        for i in range(FLOOD_PROCS)
    ]
    outs = await asyncio.gather(*(w.communicate() for w in writers))
    reports = [json.loads(out) for out, _ in outs]
    n_done = sum(r["n"] for r in reports)
    cpu_per_write = (cpu_s(procs["r0"].p.pid) - cpu0) / n_done
    router_per_write = (cpu_s(procs["router"].p.pid) - router0) / n_done
    writer_per_write = sum(r["cpu_s"] for r in reports) / n_done
    # The total over the whole span (first writer's start to last writer's end).
    span = max(r["t1"] for r in reports) - min(r["t0"] for r in reports)
    batching = ""
    if writes == "batch":
        pubs = sum(r["batches"] for r in reports)
        fallbacks = sum(r["fallbacks"] for r in reports)
        batching = (
            f"; {n_done / max(pubs, 1):.1f} writes/publication, {fallbacks} fell back to query"
        )
    print(
        f"  {label:<34}: {n_done / span:>7,.0f} writes/s acked ({n_done:,} in {span:.2f} s, "
        f"wall {time.perf_counter() - t0:.1f} s)\n"
        f"  {'':<34}  CPU per write: replica r0 {cpu_per_write * 1e6:.0f} us, writers "
        f"{writer_per_write * 1e6:.0f} us, router {router_per_write * 1e6:.0f} us{batching}"
    )
    return n_done


async def flood_writer(
    index: int,
    ep: str,
    count: int,
    db: str,
    writes: WriteMode,
    acks: int | None = None,
) -> dict[str, float]:
    """One writer process: FLOOD_TASKS concurrent robots writing count batches in all."""
    settings = SessionSettings(mode="peer", connect=(ep,), listen=("tcp/127.0.0.1:0",))
    async with (
        Bus(settings) as bus,
        BusStore(bus, acks=acks, capacity=FLOOD_CAPACITY, wait_s=60.0, writes=writes) as store,
    ):
        per = count // FLOOD_TASKS

        async def robot(j: int, cycles: range) -> None:
            actor = f"p{index}w{j}"
            robot_no = index * FLOOD_TASKS + j
            for k in cycles:
                vid = vt_id(k, robot_no, actor)
                prev = vt_id(k - 1, robot_no, actor) if k else vid
                ins = Insert(vid, 1.0 + (robot_no % 5), 2.0, 1.2 + (robot_no % 5), 2.0, 1.0)
                batch = WriteBatch(
                    k=k, actor=actor, inserts=[ins], deltas=[Delta(prev, 0.5), Delta(vid, 0.1)]
                )
                await store.write(db, batch)

        # Warm-up, not counted: one write per robot. A session that has just opened may learn
        # the replicas' tokens before all their subscriptions; its first publication then
        # reaches too few replicas and its writes finish by the query fall-back, 0.5 s later.
        await asyncio.gather(*(robot(j, range(1)) for j in range(FLOOD_TASKS)))
        warm = dict(store.batch_counters)
        t0, c0 = time.time(), time.process_time()
        await asyncio.gather(*(robot(j, range(1, per + 1)) for j in range(FLOOD_TASKS)))
        return {
            "n": per * FLOOD_TASKS,
            "t0": t0,
            "t1": time.time(),
            "cpu_s": time.process_time() - c0,
            **{k: float(v - warm[k]) for k, v in store.batch_counters.items()},
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--writer", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--count", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--db", default="flood", help=argparse.SUPPRESS)
    ap.add_argument(
        "--writes", default="query", choices=("query", "pubsub", "batch"), help=argparse.SUPPRESS
    )
    ap.add_argument("--acks", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.writer is not None:
        print(
            json.dumps(
                asyncio.run(
                    flood_writer(
                        args.writer, args.connect, args.count, args.db, args.writes, args.acks
                    )
                )
            )
        )
        return
    n = 300 if args.quick else 2000
    n_flood = 2000 if args.quick else 10_000
    if not args.quick:
        inproc(1000)
    replica_core()
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs: dict[str, Proc] = {}
    with tempfile.TemporaryDirectory(prefix="vt_bench") as tmp:
        data = Path(tmp)
        try:
            procs["router"] = Proc("services.runtime.router", "--listen", ep, "--id", f"b{port}")
            procs["router"].wait_alive()
            procs["echo"] = Proc("services.runtime.echo", "--id", "vtbench", "--connect", ep)
            for rid in ("r0", "r1", "r2"):
                procs[rid] = replica(rid, ep, data)
            for p in procs.values():
                p.wait_alive()
            asyncio.run(bus_figures(ep, data, procs, n, n_flood))
        except BaseException:
            for name, p in procs.items():
                tail = [ln for ln in p.lines if b"bad query" not in ln][-8:]
                print(f"--- {name}:", b"".join(tail).decode()[-4000:], file=sys.stderr)
            raise
        finally:
            for name, p in reversed(list(procs.items())):
                try:
                    p.stop()
                except Exception as exc:  # report and go on stopping the rest
                    print(f"stopping {name}: {exc}", file=sys.stderr)
    print(f"(cores: {os.cpu_count()}; every process shares them)")


if __name__ == "__main__":
    main()
