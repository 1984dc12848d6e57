"""The Agent core on hand-made observation sequences (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import BehaviourEvent, TrackOutRecord
from services.misuse import Misuse
from services.robot_agent import Agent, AgentParams
from services.vt_store.types import VT, NearQuery, VTId, vt_id

from .fixtures import SOURCE, obs, setup

# gas: k0-1 clean, k2 a detection, then falling: T_L = 1, 2, 3 (Track-Out starts at k5)
RISE = [100.0, 100.0, 120.0, 105.0, 104.0, 103.0, 102.0, 101.0]


def make(method: str = "vtf", params: dict | None = None) -> Agent:
    run = setup(method, params=params)  # type: ignore[arg-type]
    return Agent(
        run,
        0,
        AgentParams.from_params(run.request.params, method),
        np.random.default_rng(5),
        "t1-r0",
    )


def feed(
    agent: Agent,
    gases: list[float],
    x: float = 6.0,
    y: float = 1.0,
    k0: int = 0,
    reads=None,
    at_source: bool = False,
):
    outs = []
    for i, g in enumerate(gases):
        o = obs(k0 + i, g, x, y, at_source=at_source)
        qs = agent.reads_for(o)
        outs.append((qs, agent.step(o, {q: (reads or {}).get(q, []) for q in qs})))
    return outs


def events(outs) -> list:
    return [e for _, s in outs for e in s.events]


def test_wait_track_in_track_out_success_stores_a_vt() -> None:
    agent = make("vtf")
    outs = feed(agent, RISE)
    assert [q for q, _ in outs][5] == [NearQuery(6.0, 1.0, 0.45)]  # Track-Out start: near s
    assert all(q == [] for i, (q, _) in enumerate(outs) if i != 5)
    assert agent.behaviour == "track_out"
    assert outs[0][1].command.v_m_s == 0.0  # waiting
    assert outs[3][1].command.v_m_s > 0.0  # Track-In: already facing upwind (pi), drives
    kinds = [(e.old, e.new, e.k) for e in events(outs) if isinstance(e, BehaviourEvent)]
    assert kinds == [("wait", "track_in", 2), ("track_in", "track_out", 5)]
    # re-contact at k8: T_L would be 6
    more = feed(agent, [130.0], k0=8)
    rec = [e for e in events(more) if isinstance(e, TrackOutRecord)]
    assert len(rec) == 1
    r = rec[0]
    assert (r.outcome, r.t_l, r.k_start, r.k_end, r.branch, r.stored) == (
        "success",
        6,
        5,
        8,
        "random",
        True,
    )
    assert r.n_nearby == 0
    # The robot does not know the source: the distances are the tracker's to fill in.
    assert (r.source_dist_start_m, r.source_dist_end_m) == (None, None)
    assert -math.pi / 2 <= r.bias_rad <= math.pi / 2
    w = more[0][1].writes
    assert w is not None
    assert w.k == 8
    assert w.actor == "r0"
    assert [i.id for i in w.inserts] == [vt_id(8, 0, "r0")]
    assert w.inserts[0].q0 == 18 - 6  # random branch: u.Q = r
    assert list(w.deltas) == []
    assert agent.behaviour == "track_in"


def test_greedy_track_out_reads_s_and_s_prime_and_writes_deltas() -> None:
    agent = make("cvtf+", {"epsilon": 0.0})
    # one VT near s whose end lies in the sector of action 3 (bias 12.9 deg) at psi = 0
    a = math.pi + math.radians(12.857)
    vt = VT(VTId(7, "r1"), 6.1, 1.0, 6.1 + 0.3 * math.cos(a), 1.0 + 0.3 * math.sin(a), 9.0)
    s_q = NearQuery(6.0, 1.0, 0.45)
    outs = feed(agent, RISE[:6], reads={s_q: [vt]})
    assert agent.trackout is not None
    d = agent.method.decision
    assert d is not None
    assert (d.branch, d.action, d.q) == ("greedy", 3, 9.0)
    # moved to s' = (5.5, 1.2); the detection at k6 ends it with T_L = 4
    o = obs(6, 140.0, 5.5, 1.2)
    qs = agent.reads_for(o)
    assert qs == [NearQuery(5.5, 1.2, 0.45), s_q]
    vt_now = VT(VTId(7, "r1"), vt.sx, vt.sy, vt.ex, vt.ey, 11.0)  # moved by another robot meanwhile
    step = agent.step(o, {qs[0]: [], qs[1]: [vt_now]})
    rec = next(e for e in step.events if isinstance(e, TrackOutRecord))
    assert (rec.outcome, rec.t_l, rec.branch, rec.q_chosen, rec.n_nearby) == (
        "success",
        4,
        "greedy",
        9.0,
        1,
    )
    assert rec.bias_rad == pytest.approx(math.radians(12.857), abs=1e-4)
    w = step.writes
    assert w is not None
    r, target = 14.0, 14.0 + 0.9 * 0.0  # nothing near s': max Q' = 0
    assert w.inserts[0].q0 == pytest.approx(9.0 + 0.5 * (target - 9.0))  # Eq. 3
    assert [(dl.id, dl.dq) for dl in w.deltas] == [
        (VTId(7, "r1"), pytest.approx(1.0 * 0.5 * (target - 11.0)))
    ]
    assert r == 14.0
    del outs


def test_failure_is_not_stored_unless_asked_and_casting_follows() -> None:
    for store_failures in (False, True):
        agent = make("vtf", {"store_failures": store_failures})
        outs = feed(agent, RISE[:3] + [100.0] * 19)
        rec = [e for e in events(outs) if isinstance(e, TrackOutRecord)]
        assert [(r.outcome, r.t_l, r.stored) for r in rec] == [("failure", 19, store_failures)]
        assert agent.behaviour == "reacquire"
        writes = [s.writes for _, s in outs if s.writes is not None]
        if store_failures:
            assert [w.inserts[0].q0 for w in writes] == [0.0]
        else:
            assert writes == []


def test_bus_record_is_fixed_with_per_cycle_bias() -> None:
    agent = make("bus")
    outs = feed(agent, [*RISE, 130.0])
    assert all(q == [] for q, _ in outs)
    rec = next(e for e in events(outs) if isinstance(e, TrackOutRecord))
    assert rec.branch == "fixed"
    assert rec.method == "bus"
    assert abs(rec.bias_rad) <= math.radians(10) + 1e-12
    assert all(s.writes is None for _, s in outs)


def test_stay_does_not_move_during_a_track_out() -> None:
    agent = make("stay")
    outs = feed(agent, [*RISE, 130.0])
    assert all(s.command.v_m_s == 0.0 and s.command.omega_rad_s == 0.0 for _, s in outs[5:8])
    rec = next(e for e in events(outs) if isinstance(e, TrackOutRecord))
    assert rec.branch == "stay"


def test_finish_cuts_a_running_track_out() -> None:
    agent = make("vtf")
    feed(agent, RISE)
    [rec] = agent.finish(8)
    assert isinstance(rec, TrackOutRecord)
    assert (rec.outcome, rec.k_end, rec.stored) == ("cut", 8, False)
    assert agent.finish(9) == []


def test_step_refuses_missing_reads() -> None:
    agent = make("vtf")
    feed(agent, RISE[:5])
    with pytest.raises(ValueError, match="reads lack"):
        agent.step(obs(5, 103.0, 6.0, 1.0), {})


def test_the_agent_is_not_told_the_source_and_goes_home_on_the_referees_word() -> None:
    agent = make("bus")
    assert agent.setup.source is None
    feed(agent, RISE[:3])
    # Right at the source without the referee's call: the robot cannot know, and goes on.
    feed(agent, [100.0], x=SOURCE[0], y=SOURCE[1], k0=3)
    assert agent.behaviour != "home"
    # Far from it, with the call: home.
    near_source = feed(agent, [100.0], x=5.0, y=1.0, k0=4, at_source=True)
    assert agent.behaviour == "home"
    assert any(isinstance(e, BehaviourEvent) and e.new == "home" for e in events(near_source))
    end = agent.end
    last = feed(agent, [100.0], x=end[0] + 0.05, y=end[1], k0=5)
    assert agent.behaviour == "done"
    assert last[0][1].command.done
    assert last[0][1].command.v_m_s == 0.0


def test_dead_reckoning_over_missed_frames() -> None:
    agent = make("bus")
    feed(agent, RISE[:4])  # Track-In, driving upwind (-x) at v_max
    v, _ = agent.perception.last_cmd
    before = agent.pose
    assert before is not None
    o = obs(4, 100.0, 0.0, 0.0, seen=False)
    agent.step(o, {})
    assert agent.pose is not None
    assert agent.pose[0] == pytest.approx(before[0] - v * 0.5, abs=1e-3)


def test_robot_not_in_setup() -> None:
    run = setup("bus")
    with pytest.raises(ValueError, match="robot 9"):
        Agent(run, 9, AgentParams(), np.random.default_rng(0), None)


def test_reads_for_is_pure() -> None:
    """Asking twice, or not at all, changes nothing: the same steps follow."""
    a, b = make("vtf"), make("vtf")
    for k, g in enumerate(RISE):
        o = obs(k, g, 6.0, 1.0)
        qa = a.reads_for(o)
        assert a.reads_for(o) == qa
        sa = a.step(o, {q: [] for q in qa})
        sb = b.step(o, {q: [] for q in b.reads_for(o)})
        assert sa == sb


def test_run_timing_comes_from_the_run() -> None:
    run = setup("vtf")
    run = run.model_copy(update={"cycle_s": 0.25})
    agent = Agent(run, 0, AgentParams(), np.random.default_rng(0), "db")
    assert agent.params.cycle_s == 0.25
    assert agent.params.sector_radius_m == pytest.approx(18 * 0.15 * 0.25)


def test_private_database_reads_only_s_prime_at_the_end() -> None:
    agent = make("vtf+", {"epsilon": 0.0})
    a = math.pi + math.radians(12.857)
    vt = VT(VTId(7, "r0"), 6.1, 1.0, 6.1 + 0.3 * math.cos(a), 1.0 + 0.3 * math.sin(a), 9.0)
    feed(agent, RISE[:6], reads={NearQuery(6.0, 1.0, 0.45): [vt]})
    o = obs(6, 140.0, 5.5, 1.2)
    qs = agent.reads_for(o)
    assert qs == [NearQuery(5.5, 1.2, 0.45)]  # nobody else writes a private database
    step = agent.step(o, {qs[0]: []})
    assert step.writes is not None
    assert [(d.id, d.dq) for d in step.writes.deltas] == [
        (VTId(7, "r0"), pytest.approx(0.5 * (14.0 - 9.0)))
    ]


def test_stepping_out_of_order_is_the_shells_misuse() -> None:
    # The shell answers a re-sent observation itself and stops stepping once the run ended
    # (services/robot_agent/service.py); the core says so instead of stepping twice.
    agent = make("vtf")
    feed(agent, RISE[:3])
    with pytest.raises(Misuse, match="at cycle 2 after 2"):
        feed(agent, [100.0], k0=2)
    with pytest.raises(Misuse, match="at cycle 1 after 2"):
        feed(agent, [100.0], k0=1)
    feed(agent, [100.0], k0=4)  # a missed cycle is no misuse: cycle 3's frame never came
    agent.finish(5)
    assert agent.finish(5) == []  # a duplicate run end (the network's) stays a no-op
    with pytest.raises(Misuse, match="after finish"):
        feed(agent, [100.0], k0=6)
