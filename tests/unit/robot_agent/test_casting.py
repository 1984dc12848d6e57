"""Eq. 11 casting goals in the frame of the upwind direction (design §3.3)."""

import math

import pytest

from services.robot_agent.casting import Casting


def test_wind_along_x_gives_the_papers_formula() -> None:
    # Wind blows to +x (upwind = pi). Start (4, 2.5), x_L above it (y_L = 3.0 > y).
    c = Casting.begin(4.0, 2.5, math.pi, 4.2, 3.0, 0.8, 0.25)
    # x_g = x, y_g = y + (-1)^n * sgn(y_L - y) * n * d_ss
    assert c.goal(1) == pytest.approx((4.0, 2.5 - 0.8))
    assert c.goal(2) == pytest.approx((4.0, 2.5 + 1.6))
    assert c.goal(3) == pytest.approx((4.0, 0.25))  # 2.5 - 2.4 = 0.1, clipped inside the wall
    assert c.goal(4) == pytest.approx((4.0, 4.75))  # 2.5 + 3.2, clipped


def test_rotated_wind_casts_crosswind() -> None:
    # Wind blows to +y (upwind = -pi/2): crosswind is along x. x_L lies at larger x.
    c = Casting.begin(3.5, 3.0, -math.pi / 2, 3.8, 3.2, 0.8, 0.25)
    assert c.goal(1) == pytest.approx((2.7, 3.0))  # first leg away from x_L's side
    assert c.goal(2) == pytest.approx((5.1, 3.0))
    assert c.goal(3) == pytest.approx((3.5 - 2.4, 3.0))


def test_x_l_on_the_axis_takes_positive_side() -> None:
    c = Casting.begin(4.0, 2.5, math.pi, 4.5, 2.5, 0.8, 0.25)
    assert c.side == 1.0
