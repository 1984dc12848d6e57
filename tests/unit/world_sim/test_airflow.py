"""The computed airflow (``airflow = "cfd"``): solver, cache, sampling, and a World that uses it.

Every solve here is tiny (0.5 m cells, 2 s fan period, one period of spin-up and of record): the
properties tested do not depend on the resolution.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from protocol.messages import Command, RunRequest
from services.experiments.execution import validate
from services.experiments.overrides import from_sets
from services.world_sim import airflow_cache
from services.world_sim.airflow_cfd import FlowSpec, Solver, flow_spec, solve
from services.world_sim.cfd_wind import CfdWind
from services.world_sim.layout import layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.plume_frame import FrameGrid, frame_of, replay_frames
from services.world_sim.world import World

TINY: dict[str, float | str] = {
    "airflow": "cfd",
    "cfd_cell_m": 0.5,
    "fan_period_s": 2.0,
    "cfd_spin_up_s": 2.0,
    "cfd_record_s": 2.0,
}


@pytest.fixture(autouse=True)
def cache_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("CPT_CACHE_DIR", str(tmp_path))
    return tmp_path / "airflow"


def _spec(field: str, **extra: float | str) -> FlowSpec:
    p = WorldParams.from_params({**TINY, **extra})
    return flow_spec(field, layout_for_field(field), p)


def test_airflow_setting_is_checked() -> None:
    assert WorldParams().airflow == "kinematic"
    assert WorldParams.from_params({"airflow": "CFD"}).airflow == "cfd"
    with pytest.raises(ValueError, match="not one of kinematic, cfd"):
        WorldParams.from_params({"airflow": "lbm"})
    with pytest.raises(ValueError, match="not one of"):
        WorldParams.from_params({"airflow": 1})
    # ``cpt run --set airflow=cfd`` reaches the world
    assert from_sets(["airflow=cfd"]).world == {"airflow": "cfd"}


@pytest.mark.parametrize("field", ["S", "N"])
def test_projection_conserves_mass(field: str) -> None:
    spec = _spec(field, cfd_cell_m=0.25)
    s = Solver(spec)
    for _ in range(40):
        s.step()
        assert np.abs(s.divergence()).max() * spec.cell_m < 1e-9
    # the air moves: the inlets drive a flow of the order of their speed
    assert 0.3 < max(np.abs(s.u).max(), np.abs(s.v).max()) < 5.0


def test_fan_jet_follows_the_head() -> None:
    """Field S's head at +45 deg (t = T/4) blows up-room (+y), at -45 deg (3T/4) down-room."""
    spec = _spec("S", cfd_cell_m=0.25, fan_period_s=8.0)
    s = Solver(spec)
    per_quarter = spec.frames_per_period * spec.steps_per_frame // 4
    ahead = (slice(1, 3), slice(9, 13))  # cells 0.25-0.75 m in front of the fan, y 2.25-3.25
    signs = []
    for _ in range(8):  # quarter periods, the second period's: 5T/4, 6T/4, 7T/4, 2T
        for _ in range(per_quarter):
            s.step()
        signs.append(float(s.v[ahead].mean()))
    assert signs[4] > 0.2
    assert signs[6] < -0.2


def test_solve_is_bit_identical_and_cached(cache_root: Path) -> None:
    spec = _spec("S")
    a = airflow_cache.frames(spec)
    path = airflow_cache.path_for(spec)
    first = path.read_bytes()
    path.unlink()
    b = airflow_cache.frames(spec)
    assert path.read_bytes() == first
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.float32
    assert a.shape == (spec.record_frames, 2, *(n + 1 for n in spec.shape))
    # another setting, another file
    other = _spec("S", fan_speed_m_s=1.0)
    assert airflow_cache.path_for(other) != path
    # no temporary files left behind
    assert sorted(p.suffix for p in cache_root.iterdir()) == [".npy"]


def test_a_stale_file_of_another_shape_is_recomputed(cache_root: Path) -> None:
    spec = _spec("M")
    path = airflow_cache.path_for(spec)
    airflow_cache.write_atomic(path, np.zeros((1, 2, 3, 3), dtype=np.float32))
    got = airflow_cache.frames(spec)
    np.testing.assert_array_equal(got, solve(spec))


def test_sampling_is_bilinear_in_space_and_linear_in_time() -> None:
    spec = _spec("S")
    frames = solve(spec)
    nx, ny = spec.shape
    dx = spec.cell_m
    wind = CfdWind(spec, frames, dt_s=spec.frame_s / 4, start_s=0.0)
    rng = np.random.default_rng(3)
    z = rng.uniform(0.3, 6.7, 50) + 1j * rng.uniform(0.3, 4.7, 50)
    wind.n = 4 * 3 + 1  # a quarter of the way from frame 3 to frame 4

    def component(f: int) -> tuple[np.ndarray, np.ndarray]:
        iu = RegularGridInterpolator(
            (np.arange(nx + 1) * dx, (np.arange(ny) + 0.5) * dx), frames[f, 0, :, :ny]
        )
        iv = RegularGridInterpolator(
            ((np.arange(nx) + 0.5) * dx, np.arange(ny + 1) * dx), frames[f, 1, :nx, :]
        )
        pts = np.stack([z.real, z.imag], axis=1)
        return iu(pts), iv(pts)

    u3, v3 = component(3)
    u4, v4 = component(4)
    want = 0.75 * (u3 + 1j * v3) + 0.25 * (u4 + 1j * v4)
    got = wind.velocity(z)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(wind.velocity(z, 0.05), 0.05 * got, rtol=1e-12)
    # the record repeats
    wind.n += 4 * spec.record_frames
    np.testing.assert_allclose(wind.velocity(z), got, rtol=1e-9, atol=1e-12)


def _run(field: str, world: dict[str, float | str], seed: int = 3) -> list[str]:
    req = RunRequest(
        run="cfd",
        field=field,
        method="stay",
        n_robots=2,
        seed=seed,
        time_limit_s=10.0,
        world={**world, "spin_up_s": 5.0},
    )
    w = World(req)
    out = []
    obs = w.reset()
    while w.ended is None:
        out += [o.model_dump_json() for o in obs]
        cmds = {
            o.robot: Command(
                run="cfd", robot=o.robot, k=o.k, v_m_s=0.1, omega_rad_s=math.radians(10.0)
            )
            for o in obs
        }
        obs, truth = w.step(cmds)
        out.append(truth.model_dump_json())
    return out


@pytest.mark.parametrize("field", ["S", "N"])
def test_a_world_in_the_computed_air_is_seeded(field: str) -> None:
    cfd = _run(field, TINY)
    assert cfd == _run(field, TINY)
    assert cfd != _run(field, TINY, seed=4)
    kinematic = _run(field, {k: v for k, v in TINY.items() if k != "airflow"})
    assert cfd != kinematic


def test_replayed_plume_frames_use_the_computed_air() -> None:
    """The viewer's replay (plume_frame.replay_frames) rebuilds the run's wind: the cfd one."""
    req = RunRequest(run="pf", field="S", method="bus", seed=31, world={**TINY, "spin_up_s": 5.0})
    w = World(req)
    w.reset()
    grid = FrameGrid()
    live = [frame_of(req.run, 0, 0.0, w.plume, w.wind, grid)]
    for k in range(1, 9):
        w.step({})
        if k % 4 == 0:
            live.append(frame_of(req.run, k, w.t_s, w.plume, w.wind, grid))
    assert list(replay_frames(req, last_k=8, every=4)) == live
    kinematic = {k: v for k, v in req.world.items() if k != "airflow"}
    other = req.model_copy(update={"world": kinematic})
    assert list(replay_frames(other, last_k=8, every=4)) != live


def test_commands_compute_the_flow_before_their_runs(cache_root: Path) -> None:
    """execution.validate solves each field's flow once, so no run (nor a simulator's start
    query) waits for a solve; the kinematic air asks for none."""
    kinematic = {k: v for k, v in TINY.items() if k != "airflow"}
    validate([RunRequest(run="a", field="N", method="bus", seed=1, world=kinematic)])
    assert not cache_root.exists()
    validate(
        [
            RunRequest(run=f"r{i}", field=f, method=m, seed=i, world=TINY)
            for i, (f, m) in enumerate([("S", "bus"), ("S", "vtf"), ("N", "bus")])
        ]
    )
    assert sorted(p.name[0] for p in cache_root.iterdir()) == ["N", "S"]
    assert airflow_cache.path_for(_spec("S")).exists()


def test_the_openings_weather_repeats_with_the_record() -> None:
    """Field N's meanders and gusts repeat every record (so a run's repeat has no jump), with
    the variances of the kinematic model's OU processes."""
    spec = _spec("N", cfd_record_s=60.0, cfd_spin_up_s=60.0)
    s = Solver(spec)
    cycle = spec.record_frames * spec.steps_per_frame
    dirs, speeds = s._dirs, s._speeds
    later = dirs.shape[1] - cycle
    assert later > cycle // 2
    np.testing.assert_array_equal(dirs[:, :later], dirs[:, cycle:])
    np.testing.assert_array_equal(speeds[:, :later], speeds[:, cycle:])
    p = WorldParams()
    own = math.hypot(p.nat_meander_deg, p.nat_shared_meander_deg)
    spread = np.degrees(np.std(dirs[:, :cycle], axis=1))
    assert np.all(np.abs(spread - own) < 0.35 * own)
    assert np.all(np.abs(np.std(speeds[:, :cycle], axis=1) / p.nat_speed_m_s - p.nat_gust_cv) < 0.1)
