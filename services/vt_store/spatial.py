"""A uniform grid hash over VT start points: "which VTs start within r of p" without a full scan.

Cells are squares of ``cell_m`` metres keyed by integer coordinates. A query visits only the cells
the disc's bounding box touches, so its cost follows the number of VTs near p, not the database
size (measured in ``bench/vt_bench.py``: the window N = 100,000 costs what the answer costs).
Points are kept per cell in a dict so that eviction removes one in O(1).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Generic, TypeVar

K = TypeVar("K")
V = TypeVar("V")

DEFAULT_CELL_M = 0.25  # about half of d_th = 0.45 m (design §3.6): a query touches ~9-16 cells


class GridIndex(Generic[K, V]):
    """Maps key -> (x, y, value); answers disc queries by visiting the covering cells."""

    __slots__ = ("_cell_m", "_cells", "_where")

    def __init__(self, cell_m: float = DEFAULT_CELL_M) -> None:
        if not (cell_m > 0.0 and math.isfinite(cell_m)):
            raise ValueError(f"cell size must be a positive number of metres, got {cell_m!r}")
        self._cell_m = cell_m
        self._cells: dict[tuple[int, int], dict[K, tuple[float, float, V]]] = {}
        self._where: dict[K, tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self._where)

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        return (math.floor(x / self._cell_m), math.floor(y / self._cell_m))

    def add(self, key: K, x: float, y: float, value: V) -> None:
        self.remove(key)
        cell = self._cell(x, y)
        self._cells.setdefault(cell, {})[key] = (x, y, value)
        self._where[key] = cell

    def remove(self, key: K) -> None:
        cell = self._where.pop(key, None)
        if cell is None:
            return
        bucket = self._cells[cell]
        del bucket[key]
        if not bucket:
            del self._cells[cell]

    def within(self, x: float, y: float, r: float) -> Iterator[V]:
        """Values whose point lies at distance <= r (metres) of (x, y), in no particular order."""
        if r < 0.0:
            return
        r2 = r * r
        cx0, cy0 = self._cell(x - r, y - r)
        cx1, cy1 = self._cell(x + r, y + r)
        cells = self._cells
        if (cx1 - cx0 + 1) * (cy1 - cy0 + 1) > len(cells):
            # A huge radius: walking the occupied cells is cheaper than the empty ones.
            buckets = list(cells.values())
        else:
            buckets = [
                b
                for cx in range(cx0, cx1 + 1)
                for cy in range(cy0, cy1 + 1)
                if (b := cells.get((cx, cy))) is not None
            ]
        for bucket in buckets:
            for px, py, value in bucket.values():
                dx = px - x
                dy = py - y
                if dx * dx + dy * dy <= r2:
                    yield value
