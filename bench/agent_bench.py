"""Robot-agent benchmark: VTF cost per Track-Out and the agent's cost per control cycle.

    .venv/bin/python bench/agent_bench.py            # about 30 s on one core

1. Policy improvement + evaluation per Track-Out (design §3.5) with N VTs in the database, spread
   uniformly over the 7 m x 5 m lab (N = 200 and N = 100,000): at the start, Eq. 6 at s and the
   epsilon-greedy decision; at the end, Eq. 6 at s' for max Q', the Eq. 3 and Eq. 7 updates (cVTF
   also takes the current Q of the VTs the decision used from a second read at s). Timed twice:
   the agent's own work on the VTs the store returned ("core"), and with the in-process store's
   near-queries included ("with store": two queries per Track-Out for VTF, three for cVTF).
2. The Agent's cost per cycle (reads_for + step) inside real closed-loop runs of field M with four
   robots (the World's own cost excluded), for BUS and VTF.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from protocol.messages import RunRequest
from services.robot_agent import Agent, AgentParams, vtf
from services.seeding import robot_rng
from services.vt_store import InprocStore, Insert, WriteBatch, vt_id
from services.world_sim.world import World

P = AgentParams(min_nearby=1)  # the greedy branch, so evaluation does the Eq. 3 / Eq. 7 work


def fill(store: InprocStore, db: str, n: int, rng: np.random.Generator) -> None:
    """n VTs: starts uniform in the lab, ends up to the sector radius away, upwind-ish (psi = 0)."""
    store.create(db, capacity=n)
    batch = []
    for i in range(n):
        sx, sy = rng.uniform(0.3, 6.7), rng.uniform(0.3, 4.7)
        a = math.pi + rng.uniform(-1.7, 1.7)
        length = rng.uniform(0.05, P.sector_radius_m)
        vid = vt_id(i // 64, i % 64, f"r{i % 64}")
        batch.append(
            Insert(
                vid,
                sx,
                sy,
                sx + length * math.cos(a),
                sy + length * math.sin(a),
                rng.uniform(0, 14),
            )
        )
        if len(batch) == 64:
            store.write(db, WriteBatch(k=i // 64, actor="fill", inserts=batch))
            batch = []
    if batch:
        store.write(db, WriteBatch(k=n, actor="fill", inserts=batch))


def trackout_costs(
    n: int, trials: int
) -> tuple[dict[str, list[float]], dict[str, list[float]], float]:
    rng = np.random.default_rng(n)
    store = InprocStore(capacity=n)
    db = f"bench{n}"
    fill(store, db, n, rng)
    k = 10**6  # every fill write is visible
    points = [(rng.uniform(0.5, 6.5), rng.uniform(0.5, 4.5)) for _ in range(trials)]
    ends = [(x - rng.uniform(0.1, 1.0), y + rng.uniform(-0.5, 0.5)) for x, y in points]
    near_s = [store.near(db, x, y, P.d_th_m, k=k) for x, y in points]
    near_e = [store.near(db, x, y, P.d_th_m, k=k) for x, y in ends]
    dec_rng = np.random.default_rng(1)

    def one(i: int, reads_s: list, reads_e: list, reads_s2: list | None) -> None:
        (x, y), (ex, ey) = points[i], ends[i]
        d = vtf.decide(vtf.estimate(reads_s, x, y, 0.05, P), P, dec_rng)
        mq = vtf.max_q(vtf.estimate(reads_e, ex, ey, 0.1, P), P)
        fresh = None
        if reads_s2 is not None:  # cVTF: the current Q of the VTs the decision used
            used = {vid for vid, _, _ in d.members}
            fresh = {vt.id: vt.q for vt in reads_s2 if vt.id in used}
        vtf.evaluate(d, 8.0, mq, fresh, P)

    core = {"vtf": [], "cvtf": []}
    full = {"vtf": [], "cvtf": []}
    for shared in (False, True):
        name = "cvtf" if shared else "vtf"
        for i in range(trials):
            t0 = time.perf_counter()
            one(i, near_s[i], near_e[i], near_s[i] if shared else None)
            core[name].append(time.perf_counter() - t0)
        for i in range(trials):
            (x, y), (ex, ey) = points[i], ends[i]
            t0 = time.perf_counter()
            rs = store.near(db, x, y, P.d_th_m, k=k)
            re = store.near(db, ex, ey, P.d_th_m, k=k)
            rs2 = store.near(db, x, y, P.d_th_m, k=k) if shared else None
            one(i, rs, re, rs2)
            full[name].append(time.perf_counter() - t0)
    nearby = statistics.mean(len(r) for r in near_s)
    return core, full, nearby


def cycle_costs(method: str, seeds: range) -> list[float]:
    out = []
    for seed in seeds:
        req = RunRequest(run="b", field="M", method=method, seed=seed, time_limit_s=300.0)  # type: ignore[arg-type]
        world = World(req)
        st = world.started
        params = AgentParams.from_params({}, method)
        store = InprocStore(capacity=params.fifo_n)
        agents = {
            r.robot: Agent(st, r.robot, params, robot_rng(seed, r.robot), f"b-r{r.robot}")
            for r in st.robots
        }
        obs = world.reset()
        while world.ended is None:
            cmds = {}
            for o in obs:
                a = agents[o.robot]
                t0 = time.perf_counter()
                reads = {q: store.near(a.db or "", q.x, q.y, q.r, k=o.k) for q in a.reads_for(o)}
                s = a.step(o, reads)
                if s.writes is not None:
                    store.write(a.db or "", s.writes)
                out.append(time.perf_counter() - t0)
                cmds[o.robot] = s.command
            obs, _ = world.step(cmds)
    return out


def us(xs: list[float]) -> str:
    xs = sorted(xs)
    return (
        f"median {1e6 * statistics.median(xs):8.1f} us   p90 {1e6 * xs[int(0.9 * len(xs))]:8.1f} us"
        f"   mean {1e6 * statistics.mean(xs):8.1f} us"
    )


def main() -> None:
    print("VTF policy improvement + evaluation per Track-Out (M = 8, d_th = 0.45 m)")
    for n, trials in ((200, 2000), (100_000, 300)):
        core, full, nearby = trackout_costs(n, trials)
        print(f"  N = {n:>7}  ({nearby:7.1f} VTs within d_th on average, {trials} Track-Outs)")
        for name in ("vtf", "cvtf"):
            print(f"    {name:4s} core        {us(core[name])}")
            print(f"    {name:4s} with store  {us(full[name])}")
    print("Agent cost per cycle (reads_for + step + store), field M, 4 robots, 3 runs")
    for method in ("bus", "vtf"):
        c = cycle_costs(method, range(3))
        print(f"  {method:4s} {len(c):6d} cycles  {us(c)}")


if __name__ == "__main__":
    main()
