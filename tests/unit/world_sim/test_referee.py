"""The referee's call is the robot's former own test: "my estimated pose is within d_th of the
source" (docs/world_sim.md "Referee"), now made by the world, which alone knows the source."""

from __future__ import annotations

import math

import pytest

from protocol.messages import Command, RobotPose, RunRequest
from services.robot_agent import Agent, AgentParams
from services.seeding import robot_rng
from services.world_sim.referee import SourceReferee
from services.world_sim.world import World


def test_a_fix_within_the_radius_is_at_the_source_and_a_missed_frame_is_dead_reckoned() -> None:
    ref = SourceReferee((1.0, 2.5), 0.45, [(0, (6.0, 1.0))], 0.5)
    assert not ref.judge(0, RobotPose(robot=0, x=2.0, y=2.5, theta=math.pi))
    assert ref.judge(0, RobotPose(robot=0, x=1.4, y=2.5, theta=math.pi))
    # Missed frames: from (1.4, 2.5) heading pi at 0.15 m/s, 0.075 m a cycle towards -x.
    ref.commanded(0, 0.15, 0.0)
    assert ref.judge(0, None)  # 1.325
    ref.commanded(0, -0.15, 0.0)
    assert ref.judge(0, None)  # back to 1.4
    assert not ref.judge(0, None)  # 1.475: out


@pytest.mark.parametrize(("field", "method", "seed"), [("M", "bus", 1001), ("N", "cvtf+", 1002)])
def test_the_call_equals_the_robots_own_estimate_within_d_th_over_whole_runs(
    field: str, method: str, seed: int
) -> None:
    """Over whole runs, camera misses included, each observation's call equals the test the
    robots made before they stopped being told the source, on the pose each estimates."""
    req = RunRequest(run="ref", field=field, method=method, seed=seed, time_limit_s=400.0)
    world = World(req.model_copy(update={"world": {"cam_miss_prob": 0.2}}), sim_id="t")
    source = world.started.source_at
    briefing = world.started.briefing()
    params = AgentParams.from_params(req.params, req.method)
    agents = {
        s.robot: Agent(briefing, s.robot, params, robot_rng(seed, s.robot), None)
        for s in briefing.robots
    }
    calls = 0
    obs = world.reset()
    while world.ended is None:
        commands: dict[int, Command] = {}
        for o in obs:
            agent = agents[o.robot]
            p = agent.perception.peek(o)
            own_test = math.hypot(p.x - source.x, p.y - source.y) <= params.d_th_m
            assert o.at_source == own_test, (o.k, o.robot)
            calls += o.at_source
            commands[o.robot] = agent.step(o, {q: [] for q in agent.reads_for(o)}).command
        obs, _ = world.step(commands)
    assert calls > 0  # the runs reach the source: the comparison is not all False
