"""Camera tracks and the neighbourhood the potential field is fed (services/robot_agent/tracks.py).

The field must see the same sum over the neighbours in reach as over every other robot, bit for
bit, and agents sharing one process's tracks must do exactly what agents keeping their own do.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.messages import Command, RobotPose, RunRequest
from services.experiments.inproc import run as inproc_run
from services.robot_agent import Agent, AgentParams
from services.robot_agent.apf import FieldConfig, Obstacle, reach_m, repulsion, total_force
from services.robot_agent.tracks import Tracks
from services.seeding import robot_rng
from services.tracker.metrics import with_source_distances
from services.world_sim.world import World

CFG = FieldConfig()
speeds = st.floats(0.0, 1.0)


def test_a_robot_just_beyond_reach_exerts_no_force() -> None:
    """Worst case: head-on, both moving at each other. Just beyond ``reach_m``: nothing; just
    inside: a push."""
    v, s = 0.15, 0.3
    reach = reach_m(v, s, 0.15, CFG)
    assert reach == CFG.rho0_robot_m + 0.3 + (v + s) ** 2 / (2 * CFG.a_max_m_s2)
    for d, felt in ((reach + 1e-9, False), (reach - 1e-3, True)):
        f = repulsion(1.0, 2.0, v, 0.0, Obstacle(1.0 + d, 2.0, -s, 0.0, 0.15), 0.45, 0.04, CFG)
        assert (f != (0.0, 0.0)) is felt, (d, f)


@settings(max_examples=300)
@given(
    dx=st.floats(-3.0, 3.0),
    dy=st.floats(-3.0, 3.0),
    v=st.floats(-0.3, 0.3),
    heading=st.floats(-math.pi, math.pi),
    ovx=st.floats(-0.5, 0.5),
    ovy=st.floats(-0.5, 0.5),
)
def test_nothing_beyond_reach_repels(
    dx: float, dy: float, v: float, heading: float, ovx: float, ovy: float
) -> None:
    reach = reach_m(v, math.hypot(ovx, ovy), 0.15, CFG)
    if math.hypot(dx, dy) <= reach:
        return
    vx, vy = v * math.cos(heading), v * math.sin(heading)
    obs = Obstacle(2.0 + dx, 2.0 + dy, ovx, ovy, 0.15)
    assert repulsion(2.0, 2.0, vx, vy, obs, CFG.rho0_robot_m, CFG.eta_robot, CFG) == (0.0, 0.0)


crowds = st.lists(
    st.tuples(st.floats(0.0, 7.0), st.floats(0.0, 5.0), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)),
    min_size=16,
    max_size=60,
)


@settings(max_examples=100, deadline=None)
@given(
    crowd=crowds, x=st.floats(0.5, 6.5), y=st.floats(0.5, 4.5), v=speeds, missed=st.integers(0, 6)
)
def test_the_field_over_the_neighbours_equals_the_field_over_everyone(
    crowd: list[tuple[float, float, float, float]], x: float, y: float, v: float, missed: int
) -> None:
    tracks = Tracks(0.5, 0.15)
    # Two frames give each robot a velocity; some robots then miss frames (predicted ahead).
    tracks.update(
        0, [RobotPose(robot=i, x=cx, y=cy, theta=0.0) for i, (cx, cy, _, _) in enumerate(crowd)]
    )
    moved = [
        RobotPose(robot=i, x=min(max(cx + vx, 0.0), 7.0), y=min(max(cy + vy, 0.0), 5.0), theta=0.0)
        for i, (cx, cy, vx, vy) in enumerate(crowd)
    ]
    tracks.update(1, moved)
    tracks.update(1 + missed, moved[: len(moved) // 2])
    me = 3
    near = tracks.near(me, x, y, v, CFG)
    everyone = tracks.obstacles(me)
    assert len(everyone) == len(crowd) - 1
    assert all(o in everyone for o in near)
    assert [o for o in everyone if o in near] == near  # track order kept
    for heading in (0.0, 2.0):
        vx, vy = v * math.cos(heading), v * math.sin(heading)
        assert total_force(x, y, vx, vy, 6.0, 1.0, near, CFG) == total_force(
            x, y, vx, vy, 6.0, 1.0, everyone, CFG
        )


def _shared_tracks_run(req: RunRequest) -> tuple[list[object], list[object]]:
    """The in-process order of cycles with one Tracks for the whole fleet, fed the frame once a
    cycle, and observations without others (what a batched agent process does)."""
    world = World(req, sim_id="inproc")
    started = world.started.briefing()
    params = AgentParams.from_params(req.params, req.method)
    shared = Tracks(started.cycle_s, params.robot_radius_m)
    agents = {
        s.robot: Agent(started, s.robot, params, robot_rng(req.seed, s.robot), None, shared)
        for s in started.robots
    }
    records: list[object] = []
    events: list[object] = []
    sensed = world.reset_sensed()
    while world.ended is None:
        batch = sensed.batch()
        shared.update(batch.k, batch.poses)
        commands: dict[int, Command] = {}
        for reading in sorted(batch.readings, key=lambda r: r.robot):
            out = agents[reading.robot].step(
                batch.observation(reading.robot, with_others=False), {}
            )
            commands[reading.robot] = out.command
            for e in out.events:
                (records if e.kind == "trackout" else events).append(e)
        sensed, _ = world.step_sensed(commands)
    ended = world.ended
    for robot in sorted(agents):
        records.extend(agents[robot].finish(ended.k))
    # As a tracker records them: with their distances to the source, which no robot knows.
    source = world.started.source
    return [with_source_distances(r, source) for r in records], events  # type: ignore[arg-type]


def test_agents_sharing_tracks_do_what_agents_keeping_their_own_do() -> None:
    req = RunRequest(run="shared", field="S", method="bus", n_robots=40, seed=4, time_limit_s=90.0)
    ref = inproc_run(req)
    records, events = _shared_tracks_run(req)
    assert len(ref.trackouts) > 20
    assert sorted(records, key=lambda r: (r.robot, r.index)) == list(ref.trackouts)  # type: ignore[attr-defined]
    assert sorted(events, key=lambda e: (e.robot, e.k)) == sorted(
        ref.events, key=lambda e: (e.robot, e.k)
    )  # type: ignore[attr-defined]
