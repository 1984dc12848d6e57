"""The lab TOML and the observation rule of the lab bridge (services/ros2/lab.py)."""

from __future__ import annotations

import math
import tomllib

import pytest

from services.ros2 import topics as tp
from services.ros2 import typestore as ts
from services.ros2.lab import Lab, Readings, lab_toml, observation, observation_batch, parse_lab

LAB = """
[lab]
sim = "lab7"
arena = [7.0, 5.0]
source = [1.0, 2.5]
stale_pose_s = 1.0
lease_s = 5.0

[[robots]]
id = 0
start = [6.0, 1.0]
end = [6.5, 0.5]

[[robots]]
id = 1
start = [6.0, 2.0]
end = [6.5, 1.0]
pose = "tracker/robot1/pose"
"""


def lab() -> Lab:
    return parse_lab(tomllib.loads(LAB))


def test_the_toml_names_everything() -> None:
    lb = lab()
    assert (lb.sim, lb.arena, lb.source, lb.cycle_s) == ("lab7", (7.0, 5.0), (1.0, 2.5), 0.5)
    assert [r.id for r in lb.robots] == [0, 1]
    assert lb.robots[0].pose.name == "robot0/pose"
    assert lb.robots[1].pose.name == "tracker/robot1/pose"  # a topic named in the file
    assert lb.robots[1].pose.ros_type == ts.POSE
    assert parse_lab(tomllib.loads(lab_toml(lb))).robots[0] == lb.robots[0]


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("", r"\[lab\]"),
        ("[lab]\narena = [7, 5]\nsource = [1, 2]\n", "at least one"),
        (
            "[lab]\narena = [7]\nsource = [1, 2]\n[[robots]]\nid = 0\nstart=[1,1]\nend=[1,1]",
            "arena",
        ),
        (
            "[lab]\narena = [7, 5]\nsource = [1, 2]\n[[robots]]\nid = 3\nstart=[1,1]\nend=[1,1]",
            "ids",
        ),
    ],
)
def test_bad_labs_are_refused(text: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_lab(tomllib.loads(text))


def readings(now: float) -> dict[int, Readings]:
    r0, r1 = Readings(), Readings()
    r0.on_pose(ts.pose_stamped(3.0, 2.0, math.pi / 2, 0), now - 0.2)
    r0.on_gas(ts.gas_sensor(41.0, 0, "robot0/base_link"), now - 3.0)  # late: still the newest
    r0.on_anemometer(tp.anemometer_reading(0, 0.0, -0.3, math.pi / 2, 0), now - 0.1)
    r1.on_pose(ts.pose_stamped(7.4, 1.0, 0.0, 0), now - 2.0)  # stale: a missed frame
    return {0: r0, 1: r1}


def test_observations_take_the_newest_readings_and_miss_stale_poses() -> None:
    now = 100.0
    rd = readings(now)
    o0 = observation(lab(), "r", 0, 4, rd, now)
    assert o0.own is not None
    assert (o0.own.x, o0.own.y) == pytest.approx((3.0, 2.0))
    assert o0.gas == 41.0
    assert (o0.wind_rel_u, o0.wind_rel_v) == pytest.approx((0.0, -0.3), abs=1e-6)
    assert o0.others == []  # robot 1's pose is stale
    assert o0.t_s == 2.0
    o1 = observation(lab(), "r", 1, 4, rd, now)
    assert o1.own is None
    assert o1.gas == 0.0  # no reading yet
    assert [p.robot for p in o1.others] == [0]
    batch = observation_batch(lab(), "r", 4, [0, 1], rd, now)
    assert [p.robot for p in batch.poses] == [0]
    assert batch.observation(0).gas == 41.0


def test_a_pose_outside_the_arena_is_clamped_to_its_walls() -> None:
    rd = readings(100.0)
    rd[1].on_pose(ts.pose_stamped(7.4, -0.2, 0.0, 0), 100.0)
    own = observation(lab(), "r", 1, 0, rd, 100.0).own
    assert own is not None
    assert (own.x, own.y) == (7.0, 0.0)
