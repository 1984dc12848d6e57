"""Where a control cycle's time goes over the bus, beside the bare Zenoh round trip of the same run.

    .venv/bin/python bench/cycle_breakdown.py [--field S --method cvtf --seed 3] [--pings 200]
    .venv/bin/python bench/cycle_breakdown.py --connect tcp/127.0.0.1:PORT   # a running deployment

Without ``--connect`` it starts its own deployment (the default file on a free port, plus an echo
service as the far end of the round trips) and stops it afterwards. Then, in one run of the
script:

1. **round trip**: ``pings`` sequential queries from this process (a client of the router) to
   the echo service's queryable, with zenoh-python directly and with ``services.runtime.Bus``,
   interleaved in blocks of 20; p50 and p90 (the floor a cycle's two hand-overs stand on);
2. **in process**: the run (``services.experiments.inproc``) with ``World.step`` and the agents'
   ``step`` (with their store reads and writes) timed: the computation a cycle needs;
3. **over the bus**: the same run through the deployment, while a spy subscription in this
   process stamps every message of the run on arrival (observations, commands, truth frames,
   events, VT store writes, operations and acknowledgements; payloads decoded afterwards).
   Per cycle k it splits the wall time between the first observation of k and of k + 1 into
   - *fan-out*: first -> last observation of k (one batch per cycle for a batched agent
     process: zero; one message per robot for per-robot ones),
   - *agents*: last observation of k -> last command of k (agents' steps, store reads/writes,
     commands' hop),
   - *world*: last command of k -> first observation of k + 1 (command delivery, the world's
     step, truth frame, the observation's hop).
   The spy hears every message one router hop after its sender published it, the same hop for
   all of them, so the differences hold; the spy's own decoding happens after the run.

Prints medians and p90 per cycle, the messages per cycle by kind, and the part of a cycle the
computation of step 2 explains (the rest is hand-overs: publish, route, wake up, decode).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402  (bench: the bare baseline, as in bus_latency.py)

from deploy.deployment import DEFAULT_FILE  # noqa: E402
from protocol import decode  # noqa: E402
from protocol.batch import CommandBatch, ObservationBatch  # noqa: E402
from protocol.keys import Keys  # noqa: E402
from protocol.messages import Command, Observation, RunRequest  # noqa: E402
from services.experiments.bus_runner import embedded_deployment  # noqa: E402
from services.runtime import Bus, SessionSettings  # noqa: E402
from services.runtime.bus import _NO_CONSOLIDATION, zenoh_config  # noqa: E402

ECHO_ID = "bench"


def pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def deployment_file(base: Path) -> Path:
    """The default deployment plus an echo service (the round trips' far end)."""
    text = DEFAULT_FILE.read_text()
    text += f'\n[services.echo]\nmodule = "services.runtime.echo"\nids = ["{ECHO_ID}"]\n'
    path = base / "deployment.toml"
    path.write_text(text)
    return path


# -- 1. round trips ----------------------------------------------------------------------------


def bare_pings(settings: SessionSettings, key: str, n: int) -> list[float]:
    """``n`` sequential bare zenoh-python queries; seconds each."""
    session = zenoh.open(zenoh_config(settings))
    try:
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            replies = session.get(key, payload=b"x" * 64, consolidation=_NO_CONSOLIDATION)
            for _r in replies:
                break
            out.append(time.perf_counter() - t0)
            del replies
        return out
    finally:
        session.close()


async def adapter_pings(bus: Bus, key: str, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        await bus.query(key, payload=b"x" * 64, timeout_s=2.0)
        out.append(time.perf_counter() - t0)
    return out


async def round_trips(bus: Bus, settings: SessionSettings, key: str, n: int) -> dict[str, list]:
    got: dict[str, list[float]] = {"bare": [], "adapter": []}
    await bus.wait_queryables(key, timeout_s=30.0)
    for _ in range(max(1, n // 20)):
        got["bare"] += await asyncio.to_thread(bare_pings, settings, key, 20)
        got["adapter"] += await adapter_pings(bus, key, 20)
    return got


# -- 2. in process ----------------------------------------------------------------------------


@contextlib.contextmanager
def timed(owner: Any, name: str, into: list[float]) -> Iterator[None]:
    orig = getattr(owner, name)

    def wrapper(*a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return orig(*a, **kw)
        finally:
            into.append(time.perf_counter() - t0)

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, orig)


def inproc_costs(req: RunRequest) -> dict[str, float]:
    from services.experiments import inproc
    from services.robot_agent.agent import Agent
    from services.vt_store import InprocStore
    from services.world_sim.world import World

    world_s: list[float] = []
    agent_s: list[float] = []
    store_s: list[float] = []
    with contextlib.ExitStack() as st:
        st.enter_context(timed(World, "step", world_s))
        st.enter_context(timed(Agent, "step", agent_s))
        st.enter_context(timed(InprocStore, "near", store_s))
        st.enter_context(timed(InprocStore, "write", store_s))
        t0 = time.perf_counter()
        result = inproc.run(req)
        wall = time.perf_counter() - t0
    cycles = max(len(world_s), 1)
    return {
        "cycles": float(len(world_s)),
        "wall_s": wall,
        "world_ms": 1e3 * statistics.median(world_s),
        "agents_ms": 1e3 * sum(agent_s) / cycles,
        "store_ms": 1e3 * sum(store_s) / cycles,
        "records": float(len(result.trackouts)),
    }


# -- 3. over the bus --------------------------------------------------------------------------


class Spy:
    """Stamps (monotonic s, key, payload) of every message on the given keys, on arrival."""

    def __init__(self) -> None:
        self.log: list[tuple[float, str, str, bytes]] = []
        self.t0 = self.t_end = 0.0  # the start query sent, the tracker's end notice heard
        self.t_accepted = 0.0  # the simulator's reply to the start query

    async def listen(self, bus: Bus, kind: str, key: str, ready: asyncio.Event) -> None:
        async with bus.subscribe(key, policy="block", maxsize=65536) as sub:
            ready.set()
            async for batch in sub.batches():
                now = time.perf_counter()
                self.log.extend((now, kind, s.key, s.payload) for s in batch)


async def bus_run(bus: Bus, keys: Keys, req: RunRequest, spy: Spy) -> float:
    run = req.run
    # The fleet's observation batches, not robot/*/obs: a subscriber there would make the
    # simulator send every robot's own observation too (services/world_sim/run.py).
    kinds = {
        "obs": keys.fleet_obs(run),
        "cmd": keys.cmd(run, "*"),
        "cmd_batch": keys.host_cmd(run, "*"),
        "truth": keys.truth(run),
        "event": keys.event(run),
        "vt_write": keys.vt_write(),
        "vt_ops": keys.vt_ops(),
        "vt_ack": keys.vt_ack(),
        "announce": keys.run_announce(run),
        "brief": keys.run_brief(run),
    }
    tasks = []
    for kind, key in kinds.items():
        ready = asyncio.Event()
        tasks.append(asyncio.create_task(spy.listen(bus, kind, key, ready)))
        await ready.wait()
    try:
        async with bus.subscribe(keys.tracker_ended(run), maxsize=4) as ended:
            await bus.wait_queryables(keys.run_start(run), timeout_s=30.0)
            t0 = time.perf_counter()
            spy.t0 = t0
            replies = await bus.query(
                keys.run_start(run), payload=req, timeout_s=15.0, target="best"
            )
            spy.t_accepted = time.perf_counter()
            if not replies or not replies[0].ok:
                raise SystemExit(f"the simulator did not accept the run: {replies}")
            await ended.get(timeout_s=req.time_limit_s + 120.0)
            spy.t_end = time.perf_counter()
            return spy.t_end - t0
    finally:
        await asyncio.sleep(0.2)  # the last acknowledgements
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


def breakdown(log: list[tuple[float, str, str, bytes]]) -> dict[str, Any]:
    obs_t: dict[int, list[float]] = defaultdict(list)
    cmd_t: dict[int, list[float]] = defaultdict(list)
    kinds: Counter[str] = Counter()
    for t, kind, _key, payload in log:
        kinds[kind] += 1
        if kind == "obs":
            o = decode(payload, [Observation, ObservationBatch])
            obs_t[o.k].append(t)
        elif kind == "cmd":
            c = decode(payload, [Command])
            cmd_t[c.k].append(t)
        elif kind == "cmd_batch":
            b = decode(payload, [CommandBatch])
            cmd_t[b.k].extend(t for _ in b.commands)
    cycles = sorted(k for k in obs_t if k + 1 in obs_t and k in cmd_t)
    rows: dict[str, list[float]] = defaultdict(list)
    rows["k"] = [float(k) for k in cycles]
    for k in cycles:
        o0, o1, c1, n0 = min(obs_t[k]), max(obs_t[k]), max(cmd_t[k]), min(obs_t[k + 1])
        rows["cycle"].append(n0 - o0)
        rows["fan-out"].append(o1 - o0)
        rows["agents"].append(c1 - o1)
        rows["world"].append(n0 - c1)
    return {"rows": rows, "cycles": len(cycles), "kinds": kinds}


async def bus_part(endpoint: str, req: RunRequest, pings: int) -> dict[str, Any]:
    settings = SessionSettings(mode="client", connect=(endpoint,), listen=(), root="cpt")
    keys = settings.keys
    async with Bus(settings) as bus:
        before = await round_trips(bus, settings, keys.echo_ping(ECHO_ID), pings)
        spy = Spy()
        wall = await bus_run(bus, keys, req, spy)
        after = await round_trips(bus, settings, keys.echo_ping(ECHO_ID), pings)
    rt = {k: before[k] + after[k] for k in before}
    bd = breakdown(spy.log)
    obs = [t for t, kind, _, _ in spy.log if kind == "obs"]
    bd["to_first_obs_s"] = min(obs) - spy.t0 if obs else float("nan")
    bd["after_last_obs_s"] = spy.t_end - max(obs) if obs else float("nan")
    first = {kind: t for t, kind, _, _ in reversed(spy.log)}
    nan = float("nan")
    bd["start_s"] = {
        "accepted": spy.t_accepted - spy.t0,
        "announced": first.get("announce", nan) - spy.t0,
        "briefed": first.get("brief", nan) - spy.t0,
    }
    return {"wall_s": wall, "rt": rt, **bd}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field", default="S")
    ap.add_argument("--method", default="cvtf")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--pings", type=int, default=200, help="round trips before and after the run")
    ap.add_argument("--connect", default=None, help="a running deployment (with echo 'bench')")
    args = ap.parse_args()
    req = RunRequest(
        run=f"cycle-bd-{int(time.time())}", field=args.field, method=args.method, seed=args.seed
    )
    print(report(req, args.pings, args.connect))


def report(req: RunRequest, pings: int, connect: str | None) -> str:
    ip = inproc_costs(req)
    with contextlib.ExitStack() as stack:
        endpoint = connect
        if endpoint is None:
            base = Path(tempfile.mkdtemp(prefix="cpt-bench-cycle-"))
            endpoint = stack.enter_context(
                embedded_deployment("cpt", base / "logs", deployment_file(base))
            )
        bp = asyncio.run(bus_part(endpoint, req, pings))
    return format_report(req, ip, bp)


def tail(rows: dict[str, list[float]], slowest: int = 6) -> list[str]:
    """The cycles over twice the median: how much of the run's time they hold, which part of the
    cycle grew, and the slowest few (a mean well over the median is a tail, not a slow path)."""
    cycle = rows["cycle"]
    if not cycle:
        return []
    limit = 2 * statistics.median(cycle)
    slow = [i for i, c in enumerate(cycle) if c > limit]
    extra = {p: sum(rows[p][i] for i in slow) for p in ("agents", "world")}
    lines = [
        f"  the tail: {len(slow)} of {len(cycle)} cycles over {1e3 * limit:.2f} ms hold "
        f"{sum(cycle[i] for i in slow):.2f} s of {sum(cycle):.2f} s (agents "
        f"{extra['agents']:.2f} s, world {extra['world']:.2f} s)"
    ]
    worst = sorted(slow, key=lambda i: -cycle[i])[:slowest]
    lines.append(
        "    slowest (k: cycle = agents + world, ms): "
        + ", ".join(
            f"{int(rows['k'][i])}: {1e3 * cycle[i]:.1f} = {1e3 * rows['agents'][i]:.1f} + "
            f"{1e3 * rows['world'][i]:.1f}"
            for i in sorted(worst)
        )
    )
    return lines


def format_report(req: RunRequest, ip: dict[str, float], bp: dict[str, Any]) -> str:
    rows, n = bp["rows"], max(bp["cycles"], 1)

    def med(k: str) -> float:
        return 1e3 * statistics.median(rows[k]) if rows[k] else 0.0

    def p90(k: str) -> float:
        return 1e3 * pct(rows[k], 0.9)

    rt = bp["rt"]
    lines = [
        f"one run: field {req.field}, {req.method}, seed {req.seed}, {req.n_robots} robots, "
        f"{int(ip['cycles'])} cycles",
        f"  in process: {ip['wall_s']:.2f} s wall, {1e3 * ip['wall_s'] / max(ip['cycles'], 1):.2f} "
        f"ms/cycle; per cycle world step {ip['world_ms']:.2f} ms, agents {ip['agents_ms']:.2f} ms "
        f"(store {ip['store_ms']:.2f} ms)",
        f"  over the bus: {bp['wall_s']:.2f} s from the start query to the tracker's end notice, "
        f"{1e3 * bp['wall_s'] / n:.2f} ms/cycle ({bp['cycles']} cycles seen by the spy)",
        "  bare round trip (this client -> router -> echo process -> back), same run: "
        f"zenoh-python p50 {1e3 * statistics.median(rt['bare']):.2f} ms, "
        f"p90 {1e3 * pct(rt['bare'], 0.9):.2f}; Bus adapter p50 "
        f"{1e3 * statistics.median(rt['adapter']):.2f} ms, p90 {1e3 * pct(rt['adapter'], 0.9):.2f}",
        f"  of which: start query -> first observation {bp['to_first_obs_s']:.2f} s (spin-up, join,"
        f" subscribers), cycles {sum(rows['cycle']):.2f} s (mean "
        f"{1e3 * sum(rows['cycle']) / n:.2f} ms), last observation -> end notice "
        f"{bp['after_last_obs_s']:.2f} s",
        "  the start, s after the start query: "
        + ", ".join(f"{k} {v:.3f}" for k, v in bp["start_s"].items()),
        "  per cycle over the bus (median / p90, ms):",
    ]
    for part, what in (
        ("fan-out", "first -> last observation of k"),
        ("agents", "last observation -> last command of k"),
        ("world", "last command of k -> first observation of k+1"),
        ("cycle", "first observation of k -> of k+1"),
    ):
        lines.append(f"    {part:8s} {med(part):7.2f} / {p90(part):7.2f}   {what}")
    lines += tail(rows)
    compute = ip["world_ms"] + ip["agents_ms"]
    lines.append(
        f"  computation (in process) explains {compute:.2f} ms of the {med('cycle'):.2f} ms median "
        f"cycle ({100 * compute / max(med('cycle'), 1e-9):.0f} %); the rest is hand-overs"
    )
    kinds = bp["kinds"]
    lines.append(
        "  messages per cycle: " + ", ".join(f"{k} {kinds[k] / n:.1f}" for k in sorted(kinds))
    )
    return "\n".join(lines)


if __name__ == "__main__":
    threading.excepthook = lambda a: None  # the bare session's threads at exit
    main()
