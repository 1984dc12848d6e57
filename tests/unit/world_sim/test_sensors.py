"""Gas sensor lag and ADC, anemometer relative wind, camera noise and missed frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.world_sim.camera import Camera
from services.world_sim.params import WorldParams
from services.world_sim.sensors import (
    ADC_MAX_COUNTS,
    Anemometers,
    GasSensors,
    RobotNoise,
    robot_streams,
)


def _rngs(n: int, seed: int) -> list[np.random.Generator]:
    return robot_streams(np.random.SeedSequence(seed), n)


def test_clean_air_noise_is_one_count_and_readings_are_whole_counts() -> None:
    p = WorldParams()
    gas = GasSensors(p, _rngs(2000, 1))
    reads = np.concatenate([gas.read() for _ in range(20)])
    assert np.all(reads == np.round(reads))
    # Var of round(b + N(0, 1)) = 1 + 1/12 (quantisation adds a uniform error).
    assert np.std(reads) == pytest.approx(math.sqrt(1 + 1 / 12), rel=0.03)
    assert np.mean(reads) == pytest.approx(p.adc_baseline_counts, abs=0.05)
    # design §3.1: a 4-count margin gives well under 1 % false detections in clean air.
    diffs = np.diff(reads.reshape(20, 2000), axis=0)
    assert (diffs > 4).mean() < 0.01


def test_lag_rises_faster_than_it_decays_with_its_time_constants() -> None:
    p = WorldParams()
    gas = GasSensors(p, _rngs(1, 0))
    c = np.array([100.0])
    t_rise = 0
    while gas.state_ppm[0] < 100 * (1 - math.exp(-1)):
        gas.update(c)
        t_rise += 1
    assert t_rise * p.dt_s == pytest.approx(p.tau_rise_s, abs=p.dt_s)
    for _ in range(4000):
        gas.update(c)
    t_decay = 0
    while gas.state_ppm[0] > 100 * math.exp(-1):
        gas.update(np.array([0.0]))
        t_decay += 1
    assert t_decay * p.dt_s == pytest.approx(p.tau_decay_s, abs=p.dt_s)


def test_adc_saturates_at_ten_bits() -> None:
    gas = GasSensors(WorldParams(), _rngs(1, 0))
    gas.state_ppm[:] = 1e6
    assert gas.read()[0] == ADC_MAX_COUNTS


def test_anemometer_measures_wind_relative_to_the_moving_robot() -> None:
    p = WorldParams.from_params({"anemo_dir_noise_deg": 0.0, "anemo_speed_noise_m_s": 0.0})
    a = Anemometers(p, _rngs(1, 0))
    got = a.read(np.array([1.0 + 0.0j]), np.array([0.0 + 0.15j]))
    assert got[0] == pytest.approx(1.0 - 0.15j)
    noisy = Anemometers(WorldParams(), _rngs(5000, 0))
    r = noisy.read(np.full(5000, 1.0 + 0j), np.zeros(5000, dtype=complex))
    assert np.std(np.angle(r)) == pytest.approx(math.radians(5), rel=0.05)
    assert np.std(np.abs(r)) == pytest.approx(0.05, rel=0.05)


def test_camera_noise_and_missed_frames() -> None:
    p = WorldParams()
    cam = Camera(p, (7.0, 5.0), _rngs(20000, 0))
    z = np.full(20000, 3 + 2j)
    x, y, th, seen = cam.frame(z, np.zeros(20000))
    assert np.std(x) == pytest.approx(0.015, rel=0.05)
    assert np.std(y) == pytest.approx(0.015, rel=0.05)
    assert np.std(th) == pytest.approx(math.radians(2), rel=0.05)
    assert 1 - seen.mean() == pytest.approx(0.02, abs=0.005)


def test_robot_noise_does_not_depend_on_the_number_of_robots() -> None:
    """Each robot has its own stream: robot 0 reads the same noise alone or among 16."""
    p = WorldParams()
    few, many = GasSensors(p, _rngs(1, 7)), GasSensors(p, _rngs(16, 7))
    assert [few.read()[0] for _ in range(50)] == [many.read()[0] for _ in range(50)]
    a1, a16 = Anemometers(p, _rngs(1, 7)), Anemometers(p, _rngs(16, 7))
    w = np.full(16, 1.0 + 0.2j)
    v = np.zeros(16, dtype=complex)
    assert a1.read(w[:1], v[:1])[0] == a16.read(w, v)[0]
    c1, c16 = Camera(p, (7.0, 5.0), _rngs(1, 7)), Camera(p, (7.0, 5.0), _rngs(16, 7))
    z = np.full(16, 3 + 2j)
    f1, f16 = c1.frame(z[:1], np.zeros(1)), c16.frame(z, np.zeros(16))
    assert [float(f[0]) for f in f1] == [float(f[0]) for f in f16]


def test_noise_drawn_ahead_is_the_noise_drawn_in_place() -> None:
    # The world draws a cycle's sensor noise while the robots think (World.prepare): each
    # generator must give the same numbers in the same order, a robot dropped in between too.
    def readings(ahead: bool) -> list[list[float]]:
        noise = RobotNoise(_rngs(4, 7), lambda g: float(g.standard_normal()))
        out = []
        for k in range(6):
            if ahead:
                noise.ahead()
                noise.ahead()  # once per reading, however often asked
            if k == 3:
                noise.remove(1)
            out.append(noise.take())
        return out

    assert readings(ahead=True) == readings(ahead=False)
    assert [len(r) for r in readings(ahead=True)] == [4, 4, 4, 3, 3, 3]
