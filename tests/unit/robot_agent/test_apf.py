"""Ge and Cui 2002 repulsion: relative position and velocity."""

import math

import pytest

from services.robot_agent.apf import FieldConfig, Obstacle, repulsion, total_force

CFG = FieldConfig()


def test_far_obstacle_does_nothing() -> None:
    assert repulsion(1.0, 1.0, 0.1, 0.0, Obstacle(3.0, 1.0, 0.0, 0.0, 0.15), 0.45, 0.04, CFG) == (
        0.0,
        0.0,
    )


def test_near_resting_obstacle_pushes_away() -> None:
    fx, fy = repulsion(1.0, 1.0, 0.0, 0.0, Obstacle(1.5, 1.0, 0.0, 0.0, 0.15), 0.45, 0.04, CFG)
    assert fx < 0.0
    assert fy == pytest.approx(0.0)
    assert -fx == pytest.approx(0.04 / 0.2**2)  # the v_ro -> 0 limit: eta / rho_s^2


def test_approaching_repels_more_than_receding() -> None:
    obs = Obstacle(1.6, 1.0, 0.0, 0.0, 0.15)
    toward = repulsion(1.0, 1.0, 0.15, 0.0, obs, 0.45, 0.04, CFG)
    away = repulsion(1.0, 1.0, -0.15, 0.0, obs, 0.45, 0.04, CFG)
    assert -toward[0] > -away[0] > 0.0


def test_obstacle_moving_into_the_robot_counts_as_approach() -> None:
    # The robot rests; the other comes at it: relative velocity makes it an approach.
    resting = repulsion(1.0, 1.0, 0.0, 0.0, Obstacle(1.6, 1.0, 0.0, 0.0, 0.15), 0.45, 0.04, CFG)
    coming = repulsion(1.0, 1.0, 0.0, 0.0, Obstacle(1.6, 1.0, -0.15, 0.0, 0.15), 0.45, 0.04, CFG)
    assert -coming[0] > -resting[0]


def test_crossing_obstacle_adds_a_sideways_push() -> None:
    # The obstacle drifts towards -y while we approach it along +x: the push has a +y part
    # (the robot passes behind it) as well as the backward one.
    fx, fy = repulsion(1.0, 1.0, 0.15, 0.0, Obstacle(1.6, 1.0, 0.0, -0.1, 0.15), 0.45, 0.04, CFG)
    assert fx < 0.0
    assert fy > 0.0


def test_head_on_sidesteps_to_the_right() -> None:
    fx, fy = total_force(3.0, 2.5, 0.15, 0.0, 7.0, 2.5, [Obstacle(3.6, 2.5, -0.15, 0.0, 0.15)], CFG)
    assert fy < 0.0  # right of travel along +x is -y
    assert math.atan2(fy, fx) < 0.0


def test_walls_repel_near_them() -> None:
    fx, _ = total_force(
        0.2, 2.5, 0.0, 0.0, 0.2, 2.5, [], CFG
    )  # goal where it is, 5 cm from the wall
    assert fx > 0.0
