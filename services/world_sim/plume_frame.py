"""Decimated plume frames for watchers (``protocol.scene.PlumeFrame``), live and replayed.

Live: the world service publishes ``frame_of(world)`` every ``every`` cycles on
``run/<run>/plume``. The grid is coarse (0.2 m cells: 35 x 25 for the 7 m x 5 m lab) so a frame
costs about a millisecond to compute next to a cycle's physics, and nothing waits for it.

Replayed: the plume of a recorded run can be recomputed exactly from its request, because the
plume and the wind draw from their own random streams and never see the robots (world.py: the
seed is split into wind, plume, gas, anemometer and camera streams). ``replay_frames`` steps
only the wind and the plume through the same sub-step sequence as ``World`` (prune once per
cycle, then ``substeps`` steps), so frame k equals what the live world published at cycle k.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from protocol.messages import RunRequest
from protocol.scene import PlumeFrame
from services.seeding import world_seed
from services.world_sim.cfd_wind import CfdWind, build_air
from services.world_sim.layout import layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.plume import Plume, Wind
from services.world_sim.wind import WindField

DEFAULT_EVERY = 4  # cycles between frames: 2 s of simulated time at 0.5 s cycles
_WIND_CLIP_M_S = 19.9  # the wire's bound on a wind component is 20 m/s


@dataclass(frozen=True)
class FrameGrid:
    """Where a frame samples: concentration cells of ``cell_m``, wind cells of ``wind_cell_m``."""

    x_m: float = 7.0
    y_m: float = 5.0
    cell_m: float = 0.2
    wind_cell_m: float = 0.5
    # Levels span 1e-2 ppm (well below what the sensor resolves) to 1e3 ppm (near the source).
    c_floor_ppm: float = 1e-2
    c_max_ppm: float = 1e3

    def axes(self, cell: float) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres along x and y for a pitch of ``cell`` metres."""
        nx, ny = max(1, round(self.x_m / cell)), max(1, round(self.y_m / cell))
        return (np.arange(nx) + 0.5) * (self.x_m / nx), (np.arange(ny) + 0.5) * (self.y_m / ny)


def quantise(conc_ppm: np.ndarray, grid: FrameGrid) -> bytes:
    """Concentrations to one byte each on the log scale of ``PlumeFrame``."""
    span = math.log(grid.c_max_ppm / grid.c_floor_ppm)
    with np.errstate(divide="ignore"):
        rel = np.log(np.maximum(conc_ppm, 1e-300) / grid.c_floor_ppm) / span
    levels = np.where(conc_ppm < grid.c_floor_ppm, 0, 1 + np.rint(254.0 * np.clip(rel, 0.0, 1.0)))
    return levels.astype(np.uint8).tobytes()


def grid_concentration(plume: Plume, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``Plume.concentration`` on the grid ``xs`` x ``ys``, shape (ny, nx).

    Each isotropic Gaussian puff is separable, exp(-(dx^2 + dy^2) / 2r^2) =
    exp(-dx^2 / 2r^2) exp(-dy^2 / 2r^2), so the grid is one matrix product of a (ny, n) and an
    (n, nx) factor: (nx + ny) n exponentials instead of nx ny n (a frame in well under 1 ms).
    """
    n = plume.n
    if n == 0:
        return np.zeros((len(ys), len(xs)))
    z, r2 = plume.positions, plume.radii_sq
    amp = plume.amplitude_ppm_m3 / (r2 * np.sqrt(r2))  # the puff model's Q / ((2 pi)^1.5 r^3)
    ex = np.exp((xs[None, :] - z.real[:, None]) ** 2 * (-0.5 / r2)[:, None])  # (n, nx)
    ey = np.exp((ys[:, None] - z.imag[None, :]) ** 2 * (-0.5 / r2)[None, :])  # (ny, n)
    out: np.ndarray = (ey * amp[None, :]) @ ex
    return out


def frame_of(run: str, k: int, t_s: float, plume: Plume, wind: Wind, grid: FrameGrid) -> PlumeFrame:
    """The frame of the plume and wind as they are now."""
    xs, ys = grid.axes(grid.cell_m)
    conc = grid_concentration(plume, xs, ys)
    wx, wy = grid.axes(grid.wind_cell_m)
    zw = (wx[None, :] + 1j * wy[:, None]).ravel()
    w = wind.velocity(zw)
    u = np.clip(w.real, -_WIND_CLIP_M_S, _WIND_CLIP_M_S)
    v = np.clip(w.imag, -_WIND_CLIP_M_S, _WIND_CLIP_M_S)
    return PlumeFrame(
        run=run,
        k=k,
        t_s=t_s,
        x0_m=float(xs[0]),
        y0_m=float(ys[0]),
        cell_m=float(xs[1] - xs[0]) if len(xs) > 1 else grid.x_m,
        nx=len(xs),
        ny=len(ys),
        levels=quantise(conc, grid),
        c_floor_ppm=grid.c_floor_ppm,
        c_max_ppm=grid.c_max_ppm,
        wind_x0_m=float(wx[0]),
        wind_y0_m=float(wy[0]),
        wind_cell_m=float(wx[1] - wx[0]) if len(wx) > 1 else grid.x_m,
        wind_nx=len(wx),
        wind_ny=len(wy),
        wind_u=[round(x, 3) for x in u.tolist()],
        wind_v=[round(x, 3) for x in v.tolist()],
        n_puffs=min(plume.n, 10_000_000),
        c_peak_ppm=float(min(conc.max(initial=0.0), 1e12)),
    )


def _plume_and_wind(request: RunRequest) -> tuple[WorldParams, Plume, WindField | CfdWind]:
    """The wind and plume of ``World(request)``, built from the same streams (world.py)."""
    p = WorldParams.from_params(request.world)
    layout = layout_for_field(request.field)
    s_wind, s_plume, *_ = world_seed(request.seed).spawn(5)
    wind = build_air(request.field, layout, p, np.random.default_rng(s_wind))
    plume = Plume(
        complex(*layout.source),
        wind,
        np.random.default_rng(s_plume),
        arena_m=(layout.x_m, layout.y_m),
        release_rate_hz=p.release_rate_hz,
        r0_m=p.puff_r0_m,
        growth_m2_s=p.puff_growth_m2_s,
        sigma_m_sqrt_s=p.rel_dispersion_m_sqrt_s,
        amount_ppm_m3=p.puff_amount_ppm_m3,
        max_puffs=p.max_puffs,
    )
    return p, plume, wind


def _advance(plume: Plume, wind: WindField | CfdWind, steps: int) -> None:
    # World._physics: prune once, then each sub-step moves the plume in the wind of its time.
    plume.prune()
    for _ in range(steps):
        plume.step(prune=False)
        wind.advance()


def replay_frames(
    request: RunRequest,
    last_k: int,
    every: int = DEFAULT_EVERY,
    grid: FrameGrid | None = None,
) -> Iterator[PlumeFrame]:
    """The frames of cycles 0, every, 2 * every, ... up to ``last_k`` of a recorded run."""
    grid = grid or FrameGrid()
    p, plume, wind = _plume_and_wind(request)
    steps = round(p.spin_up_s / p.dt_s)
    for start in range(0, steps, p.substeps):  # World.reset's spin-up, in the same chunks
        _advance(plume, wind, min(p.substeps, steps - start))
    for k in range(last_k + 1):
        if k:
            _advance(plume, wind, p.substeps)
        if k % every == 0:
            yield frame_of(request.run, k, k * p.cycle_s, plume, wind, grid)
