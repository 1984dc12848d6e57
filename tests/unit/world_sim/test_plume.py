"""Plume physics: dispersion statistics independent of the step, puff bookkeeping, concentration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import RunRequest
from services.world_sim.plume import Plume
from services.world_sim.world import World


class ConstantWind:
    def __init__(self, u: complex, dt_s: float) -> None:
        self.u = u
        self.dt_s = dt_s

    def velocity(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray:
        return np.full(z.shape, self.u * scale, dtype=np.complex128)


def make_plume(
    dt: float,
    *,
    rate: float = 0.0,
    arena: tuple[float, float] = (100.0, 100.0),
    source: complex = 50 + 50j,
    sigma: float = 0.1,
    seed: int = 3,
    u: complex = 1.0 + 0.0j,
) -> Plume:
    return Plume(
        source,
        ConstantWind(u, dt),
        np.random.default_rng(seed),
        arena_m=arena,
        release_rate_hz=rate,
        r0_m=0.02,
        growth_m2_s=3e-3,
        sigma_m_sqrt_s=sigma,
        amount_ppm_m3=0.1,
        max_puffs=100_000,
    )


@pytest.mark.parametrize("dt", [0.05, 0.01])
def test_random_walk_variance_grows_as_sigma_squared_t_for_any_step(dt: float) -> None:
    # Relative dispersion is a random walk: Var = sigma^2 t per axis, whatever dt (pompy's
    # dt-scaled noise would give sigma^2 dt t instead, 20x or 100x too small here).
    sigma, t_total, n = 0.1, 2.0, 6000
    plume = make_plume(dt, sigma=sigma)
    plume.add_puffs(np.full(n, 50 + 50j), np.full(n, 4e-4))
    for _ in range(round(t_total / dt)):
        plume.step()
    z = plume.positions
    expected = sigma**2 * t_total
    assert np.var(z.real) == pytest.approx(expected, rel=0.1)
    assert np.var(z.imag) == pytest.approx(expected, rel=0.1)
    # Advection by the mean wind: 1 m/s along x for 2 s.
    assert np.mean(z.real) - 50.0 == pytest.approx(2.0, abs=0.02)
    assert np.mean(z.imag) - 50.0 == pytest.approx(0.0, abs=0.02)
    # Growth: r^2 = r0^2 + gamma t.
    assert plume.radii_sq == pytest.approx(np.full(n, 4e-4 + 3e-3 * t_total))


def test_release_is_poisson_and_every_puff_is_accounted_for() -> None:
    # Wind 1 m/s along +x from x = 1 m in a 7 m room: a puff lives ~6 s, then leaves at the wall.
    dt, rate, t_total = 0.05, 20.0, 60.0
    plume = make_plume(dt, rate=rate, arena=(7.0, 5.0), source=1.0 + 2.5j, sigma=0.05)
    for _ in range(round(t_total / dt)):
        plume.step()
        assert plume.released == plume.n + plume.removed
    expected = rate * t_total
    assert abs(plume.released - expected) < 4 * math.sqrt(expected)
    assert plume.removed > 0.8 * expected
    assert abs(plume.n - rate * 6.0) < 4 * math.sqrt(rate * 6.0) + 5
    z = plume.positions
    assert (z.real >= 0).all()
    assert (z.real <= 7).all()
    assert (z.imag >= 0).all()
    assert (z.imag <= 5).all()


def test_max_puffs_caps_the_release() -> None:
    plume = Plume(
        1 + 2.5j,
        ConstantWind(0j, 0.05),
        np.random.default_rng(0),
        arena_m=(7.0, 5.0),
        release_rate_hz=1000.0,
        r0_m=0.02,
        growth_m2_s=0.0,
        sigma_m_sqrt_s=0.0,
        amount_ppm_m3=1.0,
        max_puffs=100,
    )
    for _ in range(50):
        plume.step()
    assert plume.n == 100


def test_concentration_is_the_sum_of_gaussian_puffs() -> None:
    plume = make_plume(0.05)
    r2 = np.array([0.01, 0.04])
    plume.add_puffs(np.array([1 + 1j, 1.2 + 1j]), r2)
    q = np.array([1 + 1j, 1.1 + 1.05j, 5 + 5j])
    got = plume.concentration(q)
    want = np.zeros(3)
    for zc, rr in zip([1 + 1j, 1.2 + 1j], r2, strict=True):
        want += 0.1 / ((2 * math.pi) ** 1.5 * rr**1.5) * np.exp(-(np.abs(q - zc) ** 2) / (2 * rr))
    assert got == pytest.approx(want, rel=1e-12, abs=1e-300)
    assert got[2] < 1e-100


def test_the_garden_hose_plume_swings_at_the_fan_period() -> None:
    # Puffs ride their parcels in the sweeping jet: the crosswind centroid of the concentration
    # 3 m downwind of the source oscillates with the fan's period.
    period_s = 12.0
    w = World(
        RunRequest(
            run="hose",
            field="S",
            method="stay",
            n_robots=1,
            seed=2,
            world={"fan_period_s": period_s},
        )
    )
    w.reset()
    coord = np.linspace(0.05, 4.95, 50)
    cross = 4.0 + 1j * coord
    cen: list[float] = []
    for _ in range(480):  # 240 s, one sample per cycle
        for _ in range(w.params.substeps):
            w.plume.step()
            w.wind.advance()
        c = w.plume.concentration(cross)
        cen.append(
            float((c * coord).sum() / c.sum()) if c.sum() > 1e-6 else cen[-1] if cen else 2.5
        )
    x = np.asarray(cen) - np.mean(cen)
    power = np.abs(np.fft.rfft(x)) ** 2
    freq = np.fft.rfftfreq(len(x), w.params.cycle_s)
    peak = freq[int(np.argmax(power[1:])) + 1]
    assert 1.0 / peak == pytest.approx(period_s, rel=0.1)
    assert np.std(cen) > 0.3  # a real swing, metres
