"""Messages for watchers of a run: the decimated plume frame (docs/viewer.md).

- ``run/<run>/plume`` (pub, simulator, every ``plume_every`` cycles): ``PlumeFrame``

Nothing on the lock-step critical path reads this channel: the viewer draws it and the MCAP
export writes it as a grid. A frame is small (a few kB): the concentration on a coarse grid,
quantised to one byte per cell on a log scale, and the wind on a coarser grid for arrows.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from protocol.base import Cycle, Message, Name, NonNeg, WindComponent

MAX_GRID_CELLS = 65_536  # 256 x 256: far finer than a viewer needs
MAX_WIND_CELLS = 4096

GridSide = Annotated[int, Field(ge=1, le=256)]
Metres = Annotated[float, Field(ge=-100.0, le=100.0)]
CellSize = Annotated[float, Field(gt=0.0, le=100.0)]


class PlumeFrame(Message):
    """The plume and the wind of cycle ``k`` on coarse grids.

    Cell ``(i, j)`` (column i along x, row j along y) has its centre at
    ``(x0_m + i * cell_m, y0_m + j * cell_m)``; ``levels[j * nx + i]`` is its concentration:
    0 below ``c_floor_ppm``, else ``1 + round(254 * log(c / c_floor) / log(c_max / c_floor))``
    clipped to 255 (``level_ppm`` inverts it). The wind grid is laid out the same way with its own
    origin and pitch; ``wind_u[j * wind_nx + i]`` in m/s.
    """

    kind: Literal["plume"] = "plume"
    run: Name
    k: Cycle
    t_s: NonNeg
    x0_m: Metres
    y0_m: Metres
    cell_m: CellSize
    nx: GridSide
    ny: GridSide
    levels: Annotated[bytes, Field(max_length=MAX_GRID_CELLS)]
    c_floor_ppm: Annotated[float, Field(gt=0.0, le=1e12)]
    c_max_ppm: Annotated[float, Field(gt=0.0, le=1e12)]
    wind_x0_m: Metres
    wind_y0_m: Metres
    wind_cell_m: CellSize
    wind_nx: GridSide
    wind_ny: GridSide
    wind_u: Annotated[list[WindComponent], Field(max_length=MAX_WIND_CELLS)]
    wind_v: Annotated[list[WindComponent], Field(max_length=MAX_WIND_CELLS)]
    n_puffs: Annotated[int, Field(ge=0, le=10_000_000)] = 0
    c_peak_ppm: NonNeg = 0.0  # the highest cell of this frame, before clipping

    @model_validator(mode="after")
    def _shapes(self) -> PlumeFrame:
        if len(self.levels) != self.nx * self.ny:
            raise ValueError(f"levels holds {len(self.levels)} cells, the grid {self.nx * self.ny}")
        cells = self.wind_nx * self.wind_ny
        if len(self.wind_u) != cells or len(self.wind_v) != cells:
            raise ValueError(f"wind_u and wind_v must hold {cells} cells each")
        if self.c_max_ppm <= self.c_floor_ppm:
            raise ValueError("c_max_ppm must exceed c_floor_ppm")
        return self

    def level_ppm(self, level: int) -> float:
        """The concentration (ppm) at the lower edge of a level (0: below the floor)."""
        if level <= 0:
            return 0.0
        span = math.log(self.c_max_ppm / self.c_floor_ppm)
        return self.c_floor_ppm * math.exp(span * (level - 1) / 254.0)
