"""Plume frames: the replay recomputed from a seed equals what the live world shows, cell for cell."""

from __future__ import annotations

from functools import cache

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import decode, encode
from protocol.messages import Command, RunRequest
from protocol.scene import PlumeFrame
from services.world_sim.plume_frame import (
    FrameGrid,
    frame_of,
    grid_concentration,
    quantise,
    replay_frames,
)
from services.world_sim.world import World


def _live_frames(req: RunRequest, cycles: int, every: int) -> list[PlumeFrame]:
    """Frames of a live World whose robots drive about (they must not change the plume)."""
    w = World(req)
    w.reset()
    grid = FrameGrid()
    out = [frame_of(req.run, 0, 0.0, w.plume, w.wind, grid)]
    for k in range(1, cycles + 1):
        w.step(
            {
                r: Command(run=req.run, robot=r, k=k - 1, v_m_s=0.3, omega_rad_s=0.4 * (r - 1.5))
                for r in w.awaiting
            }
        )
        if k % every == 0:
            out.append(frame_of(req.run, k, w.t_s, w.plume, w.wind, grid))
    return out


def test_replayed_frames_equal_the_live_world_in_every_field() -> None:
    for field in ("S", "N"):
        req = RunRequest(run="pf", field=field, method="bus", seed=31)
        live = _live_frames(req, cycles=24, every=4)
        replayed = list(replay_frames(req, last_k=24, every=4))
        assert [f.k for f in replayed] == [0, 4, 8, 12, 16, 20, 24]
        assert replayed == live
        assert any(max(f.levels) > 0 for f in live), "the plume should show on the grid"


def test_another_seed_gives_another_plume() -> None:
    a = list(replay_frames(RunRequest(run="pf", field="S", method="bus", seed=1), 8, every=8))
    b = list(replay_frames(RunRequest(run="pf", field="S", method="bus", seed=2), 8, every=8))
    assert a[-1].levels != b[-1].levels


def test_separable_grid_equals_the_plume_model() -> None:
    w = World(RunRequest(run="pf", field="M", method="bus", seed=5))
    w.reset()
    xs, ys = FrameGrid().axes(0.2)
    direct = w.plume.concentration_grid(xs, ys)
    np.testing.assert_allclose(grid_concentration(w.plume, xs, ys), direct, rtol=1e-9, atol=1e-12)


@cache
def _first_frame() -> PlumeFrame:
    return next(replay_frames(RunRequest(run="pf", field="S", method="bus", seed=3), 0))


def test_a_frame_is_small_and_round_trips() -> None:
    f = _first_frame()
    wire = encode(f)
    assert len(wire) < 8000
    assert decode(wire) == f
    assert (f.nx, f.ny) == (35, 25)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.0, 1e5), min_size=1, max_size=50))
def test_levels_are_monotone_and_invert_to_a_lower_bound(conc: list[float]) -> None:
    grid = FrameGrid()
    c = np.array(conc)
    levels = np.frombuffer(quantise(c, grid), dtype=np.uint8)
    order = np.argsort(c, kind="stable")
    assert np.all(np.diff(levels[order].astype(int)) >= 0)
    assert np.all((levels == 0) == (c < grid.c_floor_ppm))
    f = _first_frame()
    for level, value in zip(levels.tolist(), conc, strict=True):
        # the level's lower edge is at most half a level step above the value (rounding)
        step = (grid.c_max_ppm / grid.c_floor_ppm) ** (0.5 / 254)
        assert (
            f.level_ppm(level) <= max(value, grid.c_floor_ppm) * step * (1 + 1e-9) or level == 255
        )
