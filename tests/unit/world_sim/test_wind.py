"""Wind fields: the fan's garden-hose lag, speed ranges, and the three fields' character."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.world_sim.layout import layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.wind import JetSpec, WindField, build_wind


def fan(decay_length_m: float) -> JetSpec:
    return JetSpec(
        at=0 + 2.5j,
        axis_rad=0.0,
        half_scope_rad=math.radians(45),
        period_s=24.0,
        phase_rad=0.3,
        dir_sigma_rad=0.0,
        dir_tau_s=2.0,
        speed_m_s=1.2,
        speed_cv=0.0,
        speed_tau_s=2.0,
        decay_length_m=decay_length_m,
    )


@pytest.mark.parametrize("decay_length_m", [0.0, 4.0])
def test_fan_direction_at_distance_s_lags_the_fan_by_the_travel_time(decay_length_m: float) -> None:
    jet = fan(decay_length_m)
    dt = 0.05
    field = WindField([jet], dt, np.random.default_rng(0), reach_m=8.7)
    for _ in range(317):
        field.advance()
    t = field.t_s
    for s in (0.5, 2.0, 4.0, 6.0):
        bearing = math.radians(20.0)  # any point at distance s, not only on the axis
        p = np.array([jet.at + s * complex(math.cos(bearing), math.sin(bearing))])
        u = field.velocity(p)[0]
        lag = s / 1.2 if decay_length_m == 0 else (s + s * s / (2 * decay_length_m)) / 1.2
        assert math.remainder(np.angle(u) - jet.head_angle(t - lag), 2 * math.pi) == pytest.approx(
            0.0, abs=2e-3
        )
        # The lag is real: the fan now points elsewhere than the air at s arriving from it.
        assert abs(math.remainder(np.angle(u) - jet.head_angle(t), 2 * math.pi)) > 0.02
        want_speed = 1.2 if decay_length_m == 0 else 1.2 / (1 + s / decay_length_m)
        assert abs(u) == pytest.approx(want_speed, rel=1e-3)


def sample(field_name: str, seconds: float = 240.0, seed: int = 5) -> np.ndarray:
    p = WorldParams()
    lay = layout_for_field(field_name)
    w = build_wind(field_name, lay, p, np.random.default_rng(seed))
    xs, ys = np.meshgrid(np.linspace(0.5, 6.5, 7), np.linspace(0.5, 4.5, 5))
    pts = (xs + 1j * ys).ravel()
    out = []
    for n in range(round(seconds / p.dt_s)):
        w.advance()
        if n % 10 == 0:
            out.append(w.velocity(pts))
    return np.array(out)


@pytest.mark.parametrize("field_name", ["M", "S", "N"])
def test_speeds_are_mostly_within_the_papers_range(field_name: str) -> None:
    speed = np.abs(sample(field_name))
    inside = ((speed >= 0.25) & (speed <= 2.0)).mean()
    assert inside > 0.9, f"only {inside:.0%} of {field_name} speeds in 0.25..2 m/s"


def test_fields_differ_in_sweep() -> None:
    # Direction spread at one point 3 m downwind: S sweeps more than M; N meanders without a fan.
    spread = {}
    for f in "MSN":
        u = sample(f)[:, 17]  # grid point (3.5, 2.5)
        spread[f] = float(np.std(np.unwrap(np.angle(u))))
    assert spread["S"] > 2 * spread["M"]
    assert spread["N"] > math.radians(10)


def test_same_seed_same_wind_different_seed_different() -> None:
    assert np.array_equal(sample("N", 20, seed=1), sample("N", 20, seed=1))
    assert not np.array_equal(sample("N", 20, seed=1), sample("N", 20, seed=2))


def test_field_name_must_be_known() -> None:
    with pytest.raises(ValueError, match="unknown field"):
        build_wind("X", layout_for_field("M"), WorldParams(), np.random.default_rng(0))
