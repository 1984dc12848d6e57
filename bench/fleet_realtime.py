"""A fleet in real time: the paper's 2 Hz cycle with robots spread over 4 agent processes.

    .venv/bin/python bench/fleet_realtime.py [--robots 16,64,256,1024] [--sim-s 10] [--agents 4]
                                             [--messages auto|robot]

For each fleet size it starts a deployment (router, tracker, one world simulator, ``--agents``
agent processes each hosting a quarter of the robots; VT replicas are not needed: method BUS),
runs one ``clock="realtime"`` run of ``--sim-s`` simulated seconds, and a spy subscription in this
process stamps every observation and command on arrival (the fleet's observation batches and the
hosts' command batches; with ``--messages robot`` the agents take one message each way per robot,
as before batching, and the spy stamps those). Fleets larger than the arena holds of the paper's
robots (278 in field M) use robots of radius ``--small-radius-m`` (world and agents). It prints:

- **tick lateness**: for cycle k, the first observation's arrival minus its schedule
  (first observation of cycle 0 + k * 0.5 s): p50, p99 and max (aim: p99 < 50 ms);
- **late commands**: commands of cycle k that reached the spy after the first observation of
  k + 1 (the world stepped without them and kept the robot's previous command);
- **dropped robots** (the run's ``RunEnded.dropped``; aim: none);
- **cost per robot per cycle**: CPU time (from /proc) of the world, the agent processes and the
  router over the run, divided by robots x cycles.

A fleet the protocol refuses (``RunRequest.n_robots`` is at most 1024 in v1) or the world refuses
(``bad_params``: more robots than the arena's start grid holds) is reported as such.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from procs import deployment_processes, process_cpu_s  # noqa: E402
from pydantic import ValidationError  # noqa: E402

from deploy.deployment import DEFAULT_FILE  # noqa: E402
from protocol import decode  # noqa: E402
from protocol.batch import CommandBatch, ObservationBatch  # noqa: E402
from protocol.messages import Command, ErrorReply, Observation, RunEnded, RunRequest  # noqa: E402
from services.experiments.bus_runner import embedded_deployment  # noqa: E402
from services.runtime import Bus, SessionSettings  # noqa: E402

CYCLE_S = 0.5
PAPER_ROBOTS_MAX = 278  # the paper's robots (radius 0.15 m) the controlled layout holds


def deployment(base: Path, n: int, agents: int, messages: str) -> Path:
    """Router, tracker, one simulator and ``agents`` agent processes (robots split in ranges)."""
    text = DEFAULT_FILE.read_text()
    head, _, _ = text.partition("[services.vt_store]")
    text = head + '[services.tracker]\nmodule = "services.tracker"\nids = ["0"]\n'
    text += '\n[services.world_sim]\nmodule = "services.world_sim"\nids = ["sim0"]\n'
    step = -(-n // agents)
    ranges = [(a * step, min(n, (a + 1) * step) - 1) for a in range(agents) if a * step < n]
    ids = ", ".join(f'"fleet{i}"' for i in range(len(ranges)))
    per = ", ".join(
        f'fleet{i} = ["--robots", "{lo}-{hi}", "--messages", "{messages}"]'
        for i, (lo, hi) in enumerate(ranges)
    )
    text += (
        f'\n[services.robot_agent]\nmodule = "services.robot_agent"\nids = [{ids}]\n'
        f"instance_args = {{ {per} }}\n"
    )
    path = base / f"fleet-{n}.toml"
    path.write_text(text)
    return path


def cpu_by_role(endpoint: str) -> dict[str, float]:
    """CPU seconds (user + system) of every process started with this router endpoint, by role."""
    out: dict[str, float] = defaultdict(float)
    for p in deployment_processes(endpoint).values():
        if p.module in ("world_sim", "robot_agent", "router", "tracker"):
            out[p.module] += process_cpu_s(p.pid)
    return out


async def one_fleet(
    endpoint: str, n: int, sim_s: float, messages: str, small_m: float
) -> dict[str, object]:
    settings = SessionSettings(mode="client", connect=(endpoint,), listen=(), root="cpt")
    keys = settings.keys
    run = f"fleet-{n}-{int(time.time())}"
    size: dict[str, bool | int | float | str] = (
        {} if n <= PAPER_ROBOTS_MAX else {"robot_radius_m": small_m}
    )
    req = RunRequest(
        run=run,
        field="M",
        method="bus",
        n_robots=n,
        seed=1,
        clock="realtime",
        time_limit_s=sim_s,
        params=size,
        world=size,
    )
    obs_t: dict[int, float] = {}
    cmd_t: list[tuple[int, float]] = []
    async with Bus(settings) as bus:
        log: list[tuple[float, str, bytes]] = []

        async def spy(kind: str, key: str, ready: asyncio.Event) -> None:
            async with bus.subscribe(key, policy="block", maxsize=1 << 17) as sub:
                ready.set()
                async for batch in sub.batches():
                    now = time.perf_counter()
                    log.extend((now, kind, s.payload) for s in batch)

        tasks = []
        # Spying on robot/*/obs would make the simulator send every robot's own observation.
        spied = [("obs", keys.fleet_obs(run)), ("cmd", keys.cmd(run, "*"))]
        spied += [("cmd", keys.host_cmd(run, "*"))]
        if messages == "robot":
            spied += [("obs", keys.obs(run, "*"))]
        for kind, key in spied:
            ready = asyncio.Event()
            tasks.append(asyncio.create_task(spy(kind, key, ready)))
            await ready.wait()
        async with bus.subscribe(keys.run_end(run), maxsize=4) as ends:
            await bus.wait_queryables(keys.run_start(run), timeout_s=30.0)
            cpu0 = cpu_by_role(endpoint)
            replies = await bus.query(
                keys.run_start(run), payload=req, timeout_s=30.0, target="best"
            )
            reply = decode(replies[0].payload) if replies else None
            if isinstance(reply, ErrorReply) or reply is None:
                for t in tasks:
                    t.cancel()
                return {"refused": reply.message if reply else "no simulator answered"}
            sample = await ends.get(timeout_s=sim_s * 4 + 120.0)
            ended = decode(sample.payload, [RunEnded])
            cpu1 = cpu_by_role(endpoint)
        await asyncio.sleep(0.3)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    for t, _kind, payload in log:
        m = decode(payload, [Observation, ObservationBatch, Command, CommandBatch])
        if isinstance(m, Observation | ObservationBatch):
            obs_t[m.k] = min(obs_t.get(m.k, t), t)
        elif isinstance(m, CommandBatch):
            cmd_t.extend((c.k, t) for c in m.commands)
        else:
            cmd_t.append((m.k, t))
    ks = sorted(obs_t)
    t0 = obs_t[ks[0]] - ks[0] * CYCLE_S
    late = [obs_t[k] - (t0 + k * CYCLE_S) for k in ks]
    late = [x - min(late) for x in late]  # the earliest tick defines the schedule's origin
    missed = sum(1 for k, t in cmd_t if k + 1 in obs_t and t > obs_t[k + 1])
    cycles = max(len(ks) - 1, 1)
    cost = {r: (cpu1.get(r, 0.0) - cpu0.get(r, 0.0)) / (n * cycles) for r in cpu1}
    return {
        "cycles": len(ks),
        "p50": statistics.median(late),
        "p99": sorted(late)[min(len(late) - 1, int(0.99 * len(late)))],
        "max": max(late),
        "missed": missed,
        "commands": len(cmd_t),
        "dropped": list(ended.dropped),
        "reason": ended.reason,
        "cost": cost,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="16,64,256,1024")
    ap.add_argument("--sim-s", type=float, default=10.0)
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--messages", choices=("auto", "robot"), default="auto")
    ap.add_argument("--small-radius-m", type=float, default=0.05)
    args = ap.parse_args()
    print(
        f"fleet in real time: field M, method BUS, 2 Hz, {args.sim_s:.0f} s per run, "
        f"robots over {args.agents} agent processes, messages {args.messages}; above "
        f"{PAPER_ROBOTS_MAX} robots of radius {args.small_radius_m} m"
    )
    for n in [int(x) for x in args.robots.split(",")]:
        try:
            RunRequest(run="probe", field="M", method="bus", n_robots=n)
        except ValidationError as exc:
            print(f"  {n:5d} robots: refused by the protocol: {exc.errors()[0]['msg']}")
            continue
        base = Path(tempfile.mkdtemp(prefix="cpt-bench-fleet-"))
        with contextlib.ExitStack() as stack:
            ep = stack.enter_context(
                embedded_deployment(
                    "cpt", base / "logs", deployment(base, n, args.agents, args.messages)
                )
            )
            r = asyncio.run(one_fleet(ep, n, args.sim_s, args.messages, args.small_radius_m))
        if "refused" in r:
            print(f"  {n:5d} robots: refused by the world: {r['refused']}")
            continue
        cost = r["cost"]
        assert isinstance(cost, dict)
        costs = ", ".join(f"{k} {1e6 * v:.0f}" for k, v in sorted(cost.items()))
        print(
            f"  {n:5d} robots: {r['cycles']} cycles, tick lateness p50 {1e3 * r['p50']:.1f} ms, "  # type: ignore[operator]
            f"p99 {1e3 * r['p99']:.1f} ms, max {1e3 * r['max']:.1f} ms; late commands "  # type: ignore[operator]
            f"{r['missed']}/{r['commands']}; dropped {r['dropped']}; CPU per robot per cycle "
            f"(us): {costs}"
        )


if __name__ == "__main__":
    main()
