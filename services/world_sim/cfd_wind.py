"""The wind of ``airflow = "cfd"``: a cached, computed flow (``airflow_cfd.py``) sampled in time
and space, behind the same interface as the kinematic ``WindField`` (``advance()``,
``velocity(z, scale)``, ``dt_s``, ``t_s``).

The recorded frames repeat: the record covers whole fan periods, and the run's wind stream draws
one start time in it (uniform over the record), so seeds differ in where in the flow's history
they start, as the kinematic fans differ in their phase. Between frames the velocity is linear in
time; in space it is bilinear on each staggered component (u on the x-faces, v on the y-faces),
points outside the room taking the nearest boundary value. One compiled loop per call, about
the cost of the kinematic lookup.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from protocol.messages import ParamValue
from services.world_sim.layout import Layout, layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.wind import WindField, build_wind

if TYPE_CHECKING:
    from services.world_sim.airflow_cfd import FlowSpec

# The solver and its cache are imported where a computed flow is asked for, not here: scipy's
# sparse and ndimage packages are 0.5 s of a simulator's start that the kinematic air never uses
# (docs/performance.md section 8.3).


@njit(cache=True)
def _bilinear(
    g: np.ndarray, f: int, c: int, x: float, y: float, nx: int, ny: int
) -> float:  # pragma: no cover - compiled
    """Bilinear value of component c of frame f at grid coordinates (x, y), clamped."""
    x = min(max(x, 0.0), nx - 1.0)
    y = min(max(y, 0.0), ny - 1.0)
    i = min(int(x), nx - 2)
    j = min(int(y), ny - 2)
    a = x - i
    b = y - j
    out: float = (
        (1.0 - a) * (1.0 - b) * g[f, c, i, j]
        + a * (1.0 - b) * g[f, c, i + 1, j]
        + (1.0 - a) * b * g[f, c, i, j + 1]
        + a * b * g[f, c, i + 1, j + 1]
    )
    return out


@njit(cache=True)
def sample_frames(
    g: np.ndarray,
    f0: int,
    f1: int,
    w: float,
    inv_dx: float,
    nx: int,
    ny: int,
    zr: np.ndarray,
    zi: np.ndarray,
    scale: float,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """out[k] = scale (u + iv) at (zr[k], zi[k]): frames f0, f1 mixed (1 - w, w)."""
    for k in range(zr.shape[0]):
        gx = zr[k] * inv_dx
        gy = zi[k] * inv_dx
        # u[i, j] sits at (i, j + 1/2) cells: grid (nx + 1) x ny; v[i, j] at (i + 1/2, j): nx x (ny + 1).
        u = (1.0 - w) * _bilinear(g, f0, 0, gx, gy - 0.5, nx + 1, ny) + w * _bilinear(
            g, f1, 0, gx, gy - 0.5, nx + 1, ny
        )
        v = (1.0 - w) * _bilinear(g, f0, 1, gx - 0.5, gy, nx, ny + 1) + w * _bilinear(
            g, f1, 1, gx - 0.5, gy, nx, ny + 1
        )
        out[k] = complex(scale * u, scale * v)


class CfdWind:
    """A field's computed flow, stepped like ``WindField``; ``velocity(z)`` anywhere, now."""

    def __init__(self, spec: FlowSpec, frames: np.ndarray, dt_s: float, start_s: float) -> None:
        self.spec = spec
        self.frames = frames
        self.dt_s = dt_s
        self._start_s = start_s
        self._nx, self._ny = spec.shape
        self._inv_dx = 1.0 / spec.cell_m
        self.n = 0

    @property
    def t_s(self) -> float:
        return self.n * self.dt_s

    def advance(self) -> None:
        self.n += 1

    def _frame_position(self) -> tuple[int, int, float]:
        count = self.frames.shape[0]
        pos = ((self._start_s + self.n * self.dt_s) / self.spec.frame_s) % count
        f0 = int(pos)
        return f0 % count, (f0 + 1) % count, pos - f0

    def velocity(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """Wind (u + iv, m/s) at positions ``z`` (complex, m) now, times ``scale``."""
        z = np.asarray(z)
        flat = np.ascontiguousarray(z.ravel())
        out = np.empty(flat.shape[0], dtype=np.complex128)
        f0, f1, w = self._frame_position()
        sample_frames(
            self.frames, f0, f1, w, self._inv_dx, self._nx, self._ny,
            np.ascontiguousarray(flat.real), np.ascontiguousarray(flat.imag), scale, out,
        )  # fmt: skip
        return out.reshape(z.shape)


def build_cfd_wind(field: str, layout: Layout, p: WorldParams, rng: np.random.Generator) -> CfdWind:
    """Field M, S or N's computed wind (cached on disk), its start time drawn from ``rng``."""
    from services.world_sim.airflow_cache import frames as cached_frames
    from services.world_sim.airflow_cfd import flow_spec

    spec = flow_spec(field, layout, p)
    frames = cached_frames(spec)
    record_s = spec.record_frames * spec.frame_s
    start = float(rng.uniform(0.0, record_s))
    return CfdWind(spec, frames, p.dt_s, start)


def build_air(
    field: str, layout: Layout, p: WorldParams, rng: np.random.Generator
) -> WindField | CfdWind:
    """The wind of ``p.airflow``: the kinematic jets (``wind.build_wind``) or the computed flow."""
    build = build_cfd_wind if p.airflow == "cfd" else build_wind
    return build(field, layout, p, rng)


def prepare_air(field: str, world: Mapping[str, ParamValue]) -> None:
    """Compute (and cache) the flow a run of these settings will read, if it asks for one.

    Commands call this before their runs start, so that no run (and no simulator answering a
    start query over the bus, whose asker waits 15 s) spends a solve's 10-20 s building its
    World. A no-op for the kinematic air and for a flow already cached.
    """
    p = WorldParams.from_params(world)
    if p.airflow == "cfd":
        from services.world_sim.airflow_cache import frames as cached_frames
        from services.world_sim.airflow_cfd import flow_spec

        cached_frames(flow_spec(field, layout_for_field(field), p))
