"""Wind fields: the fan's garden-hose lag, speed ranges, and the three fields' character."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.world_sim.layout import layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.wind import JetSpec, WindField, _ou, build_wind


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
def test_the_jet_at_distance_s_is_centred_on_the_head_angle_of_the_travel_time_ago(
    decay_length_m: float,
) -> None:
    # design §4: the parcel at distance s left the head tau(s) ago in the direction the head then
    # pointed and travelled straight: on that ray the wind is radial (upwind points back to the
    # fan) at U(s); 40 deg off that ray (outside the jet) it is weak.
    jet = fan(decay_length_m)
    dt = 0.05
    field = WindField([jet], dt, np.random.default_rng(0), reach_m=8.7)
    for _ in range(317):
        field.advance()
    t = field.t_s
    for s in (0.5, 2.0, 4.0, 6.0):
        lag = s / 1.2 if decay_length_m == 0 else (s + s * s / (2 * decay_length_m)) / 1.2
        ray = jet.head_angle(t - lag)
        p = np.array([jet.at + s * complex(math.cos(ray), math.sin(ray))])
        u = field.velocity(p)[0]
        assert math.remainder(np.angle(u) - ray, 2 * math.pi) == pytest.approx(0.0, abs=2e-3)
        # The lag is real: the fan now points elsewhere than the air at s arriving from it.
        assert abs(math.remainder(ray - jet.head_angle(t), 2 * math.pi)) > 0.02
        want_speed = 1.2 if decay_length_m == 0 else 1.2 / (1 + s / decay_length_m)
        assert abs(u) == pytest.approx(want_speed, rel=2e-2)
        off = ray + math.radians(40.0)
        q = np.array([jet.at + s * complex(math.cos(off), math.sin(off))])
        assert abs(field.velocity(q)[0]) < 0.1 * want_speed


def _bearing_error_deg(u: np.ndarray, pts: np.ndarray, inlet: complex) -> np.ndarray:
    """Angle (deg) between upwind and the bearing from the point to the inlet."""
    out: np.ndarray = np.degrees(np.abs(np.angle(-u * np.conj(inlet - pts))))
    return out


@pytest.mark.parametrize("field_name", ["M", "S"])
def test_inside_the_jet_upwind_points_back_to_the_fan(field_name: str) -> None:
    # The reviewer's measure of the old model (wind a function of the distance only): upwind
    # off the bearing to the fan by 18 deg median, 42 deg at the 90th percentile in M.
    p = WorldParams()
    w = build_wind(field_name, layout_for_field(field_name), p, np.random.default_rng(3))
    xs, ys = np.meshgrid(np.linspace(0.5, 6.5, 25), np.linspace(0.3, 4.7, 19))
    pts = (xs + 1j * ys).ravel()
    err, weak = [], []
    for n in range(round(240 / p.dt_s)):
        w.advance()
        if n % 20:
            continue
        u = w.velocity(pts)
        prof = w.jet_profile(pts)
        err.append(_bearing_error_deg(u[prof > 0.5], pts[prof > 0.5], w.jets[0].at))
        weak.append(np.abs(u[prof < 0.05]))
    e = np.concatenate(err)
    assert np.median(e) < 8.0
    assert np.percentile(e, 90) < 20.0
    assert np.median(np.concatenate(weak)) < 0.25  # off the jet only the weak room flow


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
def test_speeds_in_the_jets_are_mostly_within_the_papers_range(field_name: str) -> None:
    p = WorldParams()
    w = build_wind(field_name, layout_for_field(field_name), p, np.random.default_rng(5))
    xs, ys = np.meshgrid(np.linspace(0.5, 6.5, 13), np.linspace(0.5, 4.5, 9))
    pts = (xs + 1j * ys).ravel()
    speeds = []
    for n in range(round(240 / p.dt_s)):
        w.advance()
        if n % 10 == 0:
            speeds.append(np.abs(w.velocity(pts)[w.jet_profile(pts) > 0.5]))
    speed = np.concatenate(speeds)
    inside = ((speed >= 0.25) & (speed <= 2.0)).mean()
    assert inside > 0.9, f"only {inside:.0%} of {field_name} jet speeds in 0.25..2 m/s"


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


@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 600),
    sigma=st.floats(1e-4, 10.0),
    tau_s=st.floats(0.01, 100.0),
    dt_s=st.floats(0.001, 1.0),
    x0=st.floats(-10.0, 10.0),
)
@settings(max_examples=200, deadline=None)
def test_the_ou_streams_are_scipys_lfilter_bit_for_bit(
    seed: int, n: int, sigma: float, tau_s: float, dt_s: float, x0: float
) -> None:
    # The recursion replaced scipy.signal.lfilter (kept out of a simulator's start): every
    # seeded wind must stay the one the fingerprinted runs drew.
    from scipy.signal import lfilter

    a = math.exp(-dt_s / tau_s)
    b = sigma * math.sqrt(1.0 - a * a)
    want, _ = lfilter([b], [1.0, -a], np.random.default_rng(seed).standard_normal(n), zi=[a * x0])
    got = _ou(np.random.default_rng(seed), n, sigma, tau_s, dt_s, x0)
    assert got.tobytes() == np.asarray(want).tobytes()
