"""The compiled wind lookup and sensor exponents give the numpy formulas' results bit for bit.

The committed study's numbers depend on every bit of the world (bench/world_fingerprint.py hashes
whole runs); these properties check the two fast paths against the plain numpy formulas they
replace, on generated states: points anywhere (the opening itself, beyond the arena, ages beyond
the kept past), any scale, jets with and without decay and entrainment, and recordings in which
puffs are born part way.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.messages import Command, RunRequest
from services.world_sim.layout import layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.physics_kernels import COMPILED
from services.world_sim.plume import Plume
from services.world_sim.wind import JetSpec, WindField, build_wind
from services.world_sim.world import World


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def jet(at: complex, decay_m: float, entrainment: float, b0_m: float) -> JetSpec:
    return JetSpec(
        at=at,
        axis_rad=0.3,
        half_scope_rad=math.radians(30),
        period_s=12.0,
        phase_rad=1.0,
        dir_sigma_rad=math.radians(5),
        dir_tau_s=2.0,
        speed_m_s=1.3,
        speed_cv=0.12,
        speed_tau_s=2.0,
        decay_length_m=decay_m,
        opening_half_width_m=b0_m,
        entrainment=entrainment,
        air_dir_sigma_rad=math.radians(3),
    )


coords = st.floats(-3.0, 12.0, allow_nan=False)
points = st.lists(st.tuples(coords, coords), min_size=0, max_size=40)


@settings(max_examples=80, deadline=None)
@given(
    field=st.sampled_from(["M", "S", "N"]),
    steps=st.integers(0, 900),
    pts=points,
    scale=st.sampled_from([1.0, 0.05, 0.5, 3.7]),
    seed=st.integers(0, 2**16),
)
def test_the_fields_compiled_wind_is_the_formulas_bit_for_bit(
    field: str, steps: int, pts: list[tuple[float, float]], scale: float, seed: int
) -> None:
    w = build_wind(field, layout_for_field(field), WorldParams(), np.random.default_rng(seed))
    for _ in range(steps):
        w.advance()
    z = np.array([complex(x, y) for x, y in pts], dtype=np.complex128)
    assert same_bits(w.velocity(z, scale), w.velocity_reference(z, scale))
    # The openings themselves (s = 0: any bearing) and points around them, besides the drawn ones.
    z = np.concatenate([z, [j.at for j in w.jets], [w.jets[0].at + 1e-12]])
    assert same_bits(w.velocity(z, scale), w.velocity_reference(z, scale))


@settings(max_examples=40, deadline=None)
@given(
    decays=st.lists(st.sampled_from([0.0, 5.0]), min_size=1, max_size=3),
    entrainments=st.lists(st.sampled_from([0.0, 0.2]), min_size=3, max_size=3),
    b0=st.sampled_from([0.0, 0.2]),
    pts=points,
    steps=st.integers(0, 600),
)
def test_any_mix_of_jets_gives_the_formulas_bit_for_bit(
    decays: list[float],
    entrainments: list[float],
    b0: float,
    pts: list[tuple[float, float]],
    steps: int,
) -> None:
    jets = [
        jet(complex(0.0, 1.0 + 1.5 * i), d, e, b0)
        for i, (d, e) in enumerate(zip(decays, entrainments, strict=False))
    ]
    w = WindField(jets, 0.05, np.random.default_rng(7), reach_m=8.6, room_flow_m_s=0.05)
    for _ in range(steps):
        w.advance()
    z = np.array([complex(x, y) for x, y in pts], dtype=np.complex128)
    for scale in (1.0, 0.05):
        assert same_bits(w.velocity(z, scale), w.velocity_reference(z, scale))


def test_the_wind_keeps_the_shape_of_its_points() -> None:
    w = build_wind("N", layout_for_field("N"), WorldParams(), np.random.default_rng(1))
    z = (np.linspace(0.5, 6.5, 6)[None, :] + 1j * np.linspace(0.5, 4.5, 4)[:, None]).astype(
        np.complex128
    )
    out = w.velocity(z)
    assert out.shape == (4, 6)
    assert same_bits(out.ravel(), w.velocity_reference(z.ravel()))
    assert w.velocity(np.zeros(0, dtype=np.complex128)).shape == (0,)


@settings(max_examples=30, deadline=None)
@given(
    field=st.sampled_from(["M", "S", "N"]),
    seed=st.integers(1, 50),
    cycles=st.integers(0, 6),
    jitter=st.floats(0.0, 2.0),
    robots=st.sampled_from([1, 4, 9]),
)
def test_the_recorded_concentration_is_the_formulas_bit_for_bit(
    field: str, seed: int, cycles: int, jitter: float, robots: int
) -> None:
    w = World(RunRequest(run="k", field=field, method="stay", n_robots=robots, seed=seed))
    w.reset()
    for _ in range(cycles):
        w._physics(w.params.substeps, move=False)
    plume = w.plume
    plume.prune()
    plume.begin_record(10)
    for _ in range(10):  # puffs born part way through get r^2 = inf in the earlier rows
        plume.step(prune=False)
        w.wind.advance()
        plume.record()
    rng = np.random.default_rng(seed)
    zq = w.bodies.z + jitter * (
        rng.standard_normal((10, robots)) + 1j * rng.standard_normal((10, robots))
    )
    # On a puff itself (distance 0) too.
    zq[3, 0] = plume._rec_z[3, 0]
    got = plume.recorded_concentration(zq)
    assert same_bits(got, plume.recorded_concentration_reference(zq))
    # A read-only broadcast trajectory (robots standing still) as the world passes it.
    still = np.broadcast_to(w.bodies.z, (10, robots))
    assert same_bits(
        plume.recorded_concentration(still), plume.recorded_concentration_reference(still)
    )


def _run_messages(field: str, robots: int, seed: int) -> list[str]:
    w = World(
        RunRequest(
            run="k", field=field, method="stay", n_robots=robots, seed=seed, time_limit_s=20.0
        )
    )
    out = []
    obs = w.reset()
    while w.ended is None:
        out.extend(o.model_dump_json() for o in obs)
        cmds = {
            o.robot: Command(
                run="k", robot=o.robot, k=o.k, v_m_s=0.1, omega_rad_s=0.2 + 0.01 * o.gas
            )
            for o in obs
        }
        obs, truth = w.step(cmds)
        out.append(truth.model_dump_json())
    return out


@pytest.mark.parametrize(("field", "robots"), [("M", 1), ("N", 1), ("S", 3)])
def test_whole_runs_are_those_of_the_plain_formulas(
    field: str, robots: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # One robot: the wind at a single point, where numpy's own in-place complex product of one
    # element differs from its vectorised one; the compiled path must follow the formulas there.
    fast = _run_messages(field, robots, seed=4)
    monkeypatch.setattr(WindField, "velocity", WindField.velocity_reference)
    monkeypatch.setattr(Plume, "recorded_concentration", Plume.recorded_concentration_reference)
    assert _run_messages(field, robots, seed=4) == fast


WARM_THEN_RUN = """
from protocol.messages import Command, RunRequest
from services.world_sim import physics_kernels as pk
from services.world_sim.service import warm_kernels
from services.world_sim.world import World

kernels = (pk.jet_lookup, pk.jet_sum, pk.puff_radii_sq, pk.sensor_exponents)
warm_kernels()
warmed = [list(k.signatures) for k in kernels]
for field in ("M", "S"):
    w = World(RunRequest(run="r", field=field, method="bus", seed=3))
    w.reset_sensed()
    for k in range(3):
        w.prepare()
        w.step_observed({i: Command(run="r", robot=i, k=k, v_m_s=0.1, omega_rad_s=0.2) for i in w.ids})
print(warmed == [list(k.signatures) for k in kernels], all(warmed))
"""


@pytest.mark.skipif(not COMPILED, reason="numba is not installed: nothing to load")
def test_the_simulators_warm_up_loads_every_kernel_a_run_uses() -> None:
    """A fresh process: after ``warm_kernels`` every kernel has its signature, and runs of both
    fields compile nothing more (so a first run no longer pays numba's cache load)."""
    out = subprocess.run(
        [sys.executable, "-c", WARM_THEN_RUN], capture_output=True, text=True, check=True
    ).stdout
    assert out.split() == ["True", "True"], out
