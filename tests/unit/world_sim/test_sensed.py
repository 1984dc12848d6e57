"""A cycle's sensing, cut into messages both ways (services/world_sim/sensed.py), and fleets of
up to 1024 robots (protocol.messages.MAX_FLEET)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from protocol import decode, encode
from protocol.batch import ObservationBatch
from protocol.messages import Command, RunRequest
from services.world_sim.layout import layout_for_field, min_separation
from services.world_sim.world import World


def _weave(world: World, k: int) -> dict[int, Command]:
    return {
        r: Command(run=world.request.run, robot=r, k=k, v_m_s=0.15, omega_rad_s=0.4 * np.sin(k + r))
        for r in world.awaiting
    }


def test_the_batch_carries_what_the_per_robot_observations_carry() -> None:
    w = World(
        RunRequest(
            run="b", field="N", method="bus", n_robots=12, seed=3, world={"cam_miss_prob": 0.2}
        )
    )
    sensed = w.reset_sensed()
    missed = 0
    for k in range(30):
        # cycle 0 parks robot 5 (done): it stays in the frame, it gets no observation
        commands = _weave(w, k)
        if 5 in commands:
            commands[5] = Command(run="b", robot=5, k=k, v_m_s=0.0, omega_rad_s=0.0, done=True)
        batch = decode(encode(sensed.batch()), [ObservationBatch])  # validated on the way
        per_robot = sensed.observations()
        assert [o.robot for o in per_robot] == [r.robot for r in batch.readings] == sensed.robots
        for o in per_robot:
            assert batch.observation(o.robot) == o == sensed.observation(o.robot)
        sensed, _ = w.step_sensed(commands)
        missed += sum(p is None for p in sensed.poses)
    assert 5 not in sensed.robots
    assert any(p.robot == 5 for p in sensed.batch().poses)
    assert missed > 0  # missed frames (own None, absent from others) were among the cycles


def test_a_fleet_of_1024_small_robots_starts_and_steps() -> None:
    req = RunRequest(
        run="big",
        field="M",
        method="bus",
        n_robots=1024,
        seed=1,
        time_limit_s=2.0,
        world={"robot_radius_m": 0.05},
    )
    starts, _ = layout_for_field("M").robot_points(1024, 0.05)
    assert min_separation(starts) >= 2 * 0.05
    w = World(req)
    sensed = w.reset_sensed()
    assert len(sensed.robots) == 1024
    decode(encode(sensed.batch()), [ObservationBatch])  # in the wire's bounds and size
    _, truth = w.step_sensed(_weave(w, 0))
    assert len(truth.robots) == 1024


def test_fleet_limits_say_what_they_are() -> None:
    with pytest.raises(ValidationError, match="1024"):
        RunRequest(run="x", field="M", method="bus", n_robots=1025)
    with pytest.raises(ValueError, match=r"room for 278 .* robot_radius_m"):
        layout_for_field("M").robot_points(1024)
