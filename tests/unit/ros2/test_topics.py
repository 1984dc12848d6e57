"""The gateway's topic table and conversions (services/ros2/topics.py)."""

from __future__ import annotations

import math

import pytest

from protocol.scene import PlumeFrame
from services.ros2 import topics as tp
from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import BEST_EFFORT, RELIABLE


def test_sensor_streams_are_best_effort_and_commands_reliable() -> None:
    assert tp.pose_topic(0).qos.reliability == BEST_EFFORT
    assert tp.gas_topic(0).qos.reliability == BEST_EFFORT
    assert tp.anemometer_topic(0).qos.reliability == BEST_EFFORT
    assert tp.cmd_vel_topic(0).qos.reliability == RELIABLE
    assert tp.TF_TOPIC.qos.depth == 100
    names = [t.name for t in tp.fleet_topics(2)]
    assert names[:2] == ["/tf", "markers"]
    assert "robot1/anemometer" in names
    assert len(names) == 2 + 2 * 5


@pytest.mark.parametrize(
    ("u", "v", "theta"), [(0.3, 0.0, 0.0), (-0.1, 0.2, 2.0), (0.0, -0.5, -3.0)]
)
def test_anemometer_reads_in_the_robot_frame_and_inverts(u: float, v: float, theta: float) -> None:
    reading = tp.anemometer_reading(2, u, v, theta, 5)
    assert reading.header.frame_id == "robot2/base_link"
    assert reading.wind_speed == pytest.approx(math.hypot(u, v))
    assert -math.pi < reading.wind_direction <= math.pi
    back = tp.wind_rel_of(reading, theta)
    assert back == pytest.approx((u, v), abs=1e-6)  # float32 on the wire


def test_a_wind_along_the_heading_reads_zero_degrees() -> None:
    assert tp.anemometer_reading(0, 0.0, 0.4, math.pi / 2, 0).wind_direction == pytest.approx(0.0)


def test_trackout_markers_keep_one_id_per_robot_and_index() -> None:
    to = {"robot": 3, "index": 2, "start": [1.0, 1.0], "end": [2.0, 1.5], "outcome": "failure"}
    m = tp.trackout_marker(to, 4, 7)
    assert (m.ns, m.id) == ("trackouts", 2 * 4 + 3)
    assert (m.color.r, m.color.g) == pytest.approx((0xD6 / 255, 0x27 / 255))
    assert [(p.x, p.y) for p in m.points] == [(1.0, 1.0), (2.0, 1.5)]


def test_plume_marker_draws_only_cells_with_gas() -> None:
    levels = bytes([0, 10, 0, 255, 0, 0])
    frame = PlumeFrame(
        run="r",
        k=4,
        t_s=2.0,
        x0_m=0.25,
        y0_m=0.25,
        cell_m=0.5,
        nx=3,
        ny=2,
        levels=levels,
        c_floor_ppm=0.1,
        c_max_ppm=100.0,
        wind_x0_m=0.0,
        wind_y0_m=0.0,
        wind_cell_m=1.0,
        wind_nx=1,
        wind_ny=1,
        wind_u=[0.0],
        wind_v=[0.0],
    )
    m = tp.plume_marker(frame, 9)
    assert m.type == m.CUBE_LIST
    assert [(p.x, p.y) for p in m.points] == [(0.75, 0.25), (0.25, 0.75)]
    assert len(m.colors) == 2
    assert m.scale.x == 0.5
    ts.encode(ts.marker_array([m]), ts.MARKERS)  # serialisable


def test_arena_markers() -> None:
    arena = {
        "x_m": 7.0,
        "y_m": 5.0,
        "source": [1.0, 2.5],
        "robots": [{"id": 0, "start": [6.0, 1.0], "end": [6.5, 0.5]}],
    }
    ms = tp.arena_markers(arena, 0)
    walls = next(m for m in ms if m.ns == "arena")
    assert [(p.x, p.y) for p in walls.points][2] == (7.0, 5.0)
    source = next(m for m in ms if m.ns == "source")
    assert (source.pose.position.x, source.pose.position.y) == (1.0, 2.5)
    assert {m.ns for m in ms} == {"arena", "source", "start", "end"}


def test_in_a_lab_the_gateway_leaves_the_robots_topics_to_them() -> None:
    names = {t.name for t in tp.fleet_topics(2, robots_own=False)}
    assert names == {"/tf", "markers", "robot0/behaviour", "robot1/behaviour"}
