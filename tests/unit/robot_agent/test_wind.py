import math

import pytest

from services.robot_agent.wind_estimate import WindEstimate, absolute_wind, direction


def test_absolute_wind_adds_robot_velocity() -> None:
    # Wind 0.6 m/s to +x; robot driving upwind (-x) at 0.15 m/s reads 0.75 relative.
    u, v = absolute_wind(0.75, 0.0, 0.15, math.pi)
    assert (u, v) == pytest.approx((0.6, 0.0))


def test_moving_average_over_four_samples() -> None:
    w = WindEstimate(4)
    for s in [(1.0, 0.0), (0.0, 1.0), (1.0, 0.0), (0.0, 1.0)]:
        mean = w.add(*s)
    assert mean == pytest.approx((0.5, 0.5))
    assert w.with_sample(0.0, 1.0) == pytest.approx((0.25, 0.75))  # oldest dropped
    assert w.add(4.0, 0.0) == pytest.approx((1.25, 0.5))
    assert direction(0.0, 1.0) == pytest.approx(math.pi / 2)  # psi: blows towards +y
