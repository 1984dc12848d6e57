"""Closed loop in one process: the real World core, four Agents and the in-process VT store.

Checks what a user of the agent cares about in a whole run of field M: every robot leaves Wait,
Track-Outs happen and end both ways, no robot touches another or a wall, every robot gets home so
the run ends, VTF's database holds exactly the stored Track-Outs, and the same seed gives the
same run.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import pytest

from protocol.messages import BehaviourEvent, Collision, RunEnded, RunRequest, TrackOutRecord
from services.robot_agent import Agent, AgentParams
from services.seeding import robot_rng
from services.vt_store import InprocStore
from services.world_sim.world import World


@dataclass
class Outcome:
    ended: RunEnded
    records: list[TrackOutRecord] = field(default_factory=list)
    behaviours: list[BehaviourEvent] = field(default_factory=list)
    collisions: list[Collision] = field(default_factory=list)
    stored_in_db: int = 0


def closed_loop(method: str, seed: int, n_robots: int = 4) -> Outcome:
    req = RunRequest(
        run="cl", field="M", method=method, n_robots=n_robots, seed=seed, time_limit_s=400.0
    )  # type: ignore[arg-type]
    world = World(req)
    started = world.started
    params = AgentParams.from_params(req.params, method)
    store = InprocStore(capacity=params.fifo_n)
    agents = {
        r.robot: Agent(
            started,
            r.robot,
            params,
            robot_rng(seed, r.robot),
            (started.vt_db or f"cl-r{r.robot}") if params.learns else None,
        )
        for r in started.robots
    }
    out_records: list[TrackOutRecord] = []
    out_behaviours: list[BehaviourEvent] = []
    collisions: list[Collision] = []
    obs = world.reset()
    while world.ended is None:
        commands = {}
        for o in obs:
            agent = agents[o.robot]
            queries = agent.reads_for(o)
            assert agent.db is not None or not queries
            reads = {q: store.near(agent.db or "", q.x, q.y, q.r, k=o.k) for q in queries}
            step = agent.step(o, reads)
            if step.writes is not None:
                assert agent.db is not None
                store.write(agent.db, step.writes)
            commands[o.robot] = step.command
            for e in step.events:
                (out_records if isinstance(e, TrackOutRecord) else out_behaviours).append(e)
        obs, truth = world.step(commands)
        collisions.extend(truth.collisions)
    for agent in agents.values():
        out_records.extend(e for e in agent.finish(world.k) if isinstance(e, TrackOutRecord))
    stored = sum(len(store.dump(db)) for db in store.databases())
    return Outcome(world.ended, out_records, out_behaviours, collisions, stored)


@pytest.mark.parametrize("method", ["bus", "rbus", "vtf", "cvtf+", "stay"])
def test_four_robots_complete_a_run_in_field_m(method: str) -> None:
    out = closed_loop(method, seed=2)
    assert out.ended.reason == "all_home"
    left_wait = {e.robot for e in out.behaviours if e.old == "wait"}
    assert left_wait == {0, 1, 2, 3}
    parked = {e.robot for e in out.behaviours if e.new == "done"}
    assert parked == {0, 1, 2, 3}
    outcomes = Counter(r.outcome for r in out.records)
    assert outcomes["success"] >= 1
    assert outcomes["failure"] >= 1
    assert out.collisions == []
    for r in out.records:
        assert r.k_end > r.k_start
        if r.outcome == "success":
            assert 4 <= r.t_l <= 18
    if method in ("vtf", "cvtf+"):
        assert out.stored_in_db == sum(r.stored for r in out.records)
        assert all(r.stored == (r.outcome == "success") for r in out.records)
        assert {r.branch for r in out.records} <= {"random", "greedy", "explore"}
    else:
        assert out.stored_in_db == 0
        assert {r.branch for r in out.records} == ({"stay"} if method == "stay" else {"fixed"})


def test_same_seed_same_run() -> None:
    a = closed_loop("cvtf+", seed=5)
    b = closed_loop("cvtf+", seed=5)
    assert a.records == b.records
    assert a.ended == b.ended


def test_cvtf_plus_uses_the_shared_database_greedily() -> None:
    out = closed_loop("cvtf+", seed=2)
    assert any(r.branch == "greedy" for r in out.records)
