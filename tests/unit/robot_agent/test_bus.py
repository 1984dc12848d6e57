"""Eq. 1 (BUS) and Eq. 9 (rBUS) in the paper's Fig. 2 case."""

import math

import pytest

from services.robot_agent.angles import wrap
from services.robot_agent.trackout import bus_bias, bus_heading

TEN = math.radians(10)


def fig2_case() -> tuple[float, float, float, float, float]:
    """Wind psi(k-1) = 0 (blowing to +x); the robot went upwind from x_L; then psi turned +20 deg."""
    x_l, y_l = 4.0, 2.5
    psi_before = 0.0
    # one cycle upwind: x(k) = x_L + 0.075 m along psi(k-1) + pi, so angle(x(k) -> x_L) = psi(k-1)
    x, y = (
        x_l + 0.075 * math.cos(psi_before + math.pi),
        y_l + 0.075 * math.sin(psi_before + math.pi),
    )
    psi_now = math.radians(20)  # anticlockwise shift
    return psi_now, x, y, x_l, y_l


def test_bus_turns_anticlockwise_away_from_the_departing_plume() -> None:
    psi, x, y, x_l, y_l = fig2_case()
    beta = bus_bias(psi, x, y, x_l, y_l, TEN, reverse=False)
    assert beta == pytest.approx(TEN)
    theta = bus_heading(psi, beta)
    assert theta == pytest.approx(wrap(psi + math.radians(190)))
    # theta(k) > theta(k-1) = psi(k-1) + 180 deg: an anticlockwise turn
    assert wrap(theta - (0.0 + math.pi)) > 0


def test_rbus_turns_the_other_way() -> None:
    psi, x, y, x_l, y_l = fig2_case()
    beta = bus_bias(psi, x, y, x_l, y_l, TEN, reverse=True)
    assert beta == pytest.approx(-TEN)
    assert bus_heading(psi, beta) == pytest.approx(wrap(psi + math.radians(170)))


def test_clockwise_shift_flips_bus() -> None:
    _, x, y, x_l, y_l = fig2_case()
    assert bus_bias(math.radians(-20), x, y, x_l, y_l, TEN, reverse=False) == pytest.approx(-TEN)


def test_wrap_is_used_across_pi() -> None:
    # psi near pi and the bearing just past -pi: the raw difference is ~2 pi, the wrapped one small.
    x_l, y_l = 4.0, 2.5
    x, y = x_l + 0.1 * math.cos(-math.pi + 0.01), y_l + 0.1 * math.sin(-math.pi + 0.01)
    # bearing x -> x_L = atan2 of (x_L - x) = 0.01 rad; psi = 0.05 rad -> positive
    assert bus_bias(0.05, x, y, x_l, y_l, TEN, reverse=False) == pytest.approx(TEN)
    x2, y2 = x_l - 0.1 * math.cos(math.pi - 0.01), y_l - 0.1 * math.sin(math.pi - 0.01)
    # bearing = pi - 0.01; psi = -pi + 0.02 is 0.03 rad anticlockwise of it
    assert bus_bias(-math.pi + 0.02, x2, y2, x_l, y_l, TEN, reverse=False) == pytest.approx(TEN)
