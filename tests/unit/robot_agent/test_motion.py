import math

import pytest

from services.robot_agent.motion import drive_speed, rotate_then_drive

RATE = math.radians(30)


def test_ninety_degree_turn_costs_six_cycles_then_drives() -> None:
    heading, cycles = 0.0, 0
    while True:
        v, omega = rotate_then_drive(heading, math.pi / 2, 0.15, 0.15, RATE, 0.5)
        if v > 0:
            break
        assert omega == pytest.approx(RATE)
        heading += omega * 0.5
        cycles += 1
    assert cycles == 6
    assert v == pytest.approx(0.15)


def test_turns_the_short_way_across_pi() -> None:
    v, omega = rotate_then_drive(math.radians(170), math.radians(-170), 0.15, 0.15, RATE, 0.5)
    # 20 deg to go anticlockwise: more than one cycle's 15 deg, so it rotates in place
    assert v == 0.0
    assert omega == pytest.approx(RATE)


def test_small_error_drives_and_corrects() -> None:
    v, omega = rotate_then_drive(0.0, math.radians(10), 1.0, 0.15, RATE, 0.5)
    assert v == pytest.approx(0.15 * math.cos(math.radians(10)))
    assert omega == pytest.approx(math.radians(10) / 0.5)


def test_drive_speed() -> None:
    assert drive_speed(4.0, 1.0, 0.15, 0.5) == 0.15
    assert drive_speed(0.05, 1.0, 0.15, 0.5) == pytest.approx(0.1)  # do not overshoot the goal
    assert drive_speed(4.0, 0.5, 0.15, 0.5) == pytest.approx(0.075)  # repulsion eats half the pull
    assert drive_speed(4.0, 3.0, 0.15, 0.5) == 0.15


def test_instant_turn_rate_drives_at_once_along_the_wanted_heading() -> None:
    v, omega = rotate_then_drive(0.0, math.pi / 2, 0.15, 0.15, math.inf, 0.5)
    assert v == pytest.approx(0.15)
    assert omega == pytest.approx((math.pi / 2) / 0.5)


def test_instant_is_a_valid_turn_rate_parameter() -> None:
    from services.robot_agent.params import AgentParams

    for raw in ("instant", 0, math.inf):
        assert math.isinf(AgentParams.from_params({"turn_rate_deg_s": raw}, "bus").turn_rate_rad_s)
