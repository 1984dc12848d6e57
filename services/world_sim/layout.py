"""Lab layouts as data (``layouts.toml``) and the start/end points of any number of robots.

A field picks its layout: M and S the controlled layout (fan on the x = 0 wall), N the naturally
ventilated one (door and window in the y = 0 wall). The layout file lists four start and four end
points (the paper's four robots). Runs with more robots get derived points, deterministically from
the layout data alone:

- end points: the listed ones, then the layout's ``extra_ends`` in order (a single row along the
  walls, ``end_pitch_m`` apart: two radii plus d_th plus 5 cm, so a parked robot never repels or
  boxes in one arriving at its neighbour's place and every end point is reachable from the room
  whatever the others' state), then lattice nodes of pitch ``end_pitch_m`` inside the end zones
  (nearest a zone's centre first, zones in turn) one pitch from every start and end point. When
  those are full, a robot's end point is its own start point (it parks where it began).
- start points: the listed ones first, then the nodes of a square lattice of pitch
  ``start_pitch_m`` (the listed starts' spacing, anchored at the first listed start), first those
  inside the start zone, then the rest of the arena, each group ordered by distance to the start
  zone's centre (ties by x, then y), nodes inside an end zone last; if that lattice has no
  room for the crowd (big crowds), all derived starts come from a dense lattice of pitch ``grid_pitch_m`` anchored at the start
  zone's lower-left corner. Nodes closer than ``wall_margin_m`` to a wall, within
  ``source_keepout_m`` of the source, or closer than the lattice's pitch to an already chosen
  start or to an end point are skipped. A crowd on the dense lattice gets no wall-row end points
  (they would cost it lattice nodes): the listed ends, then the end zones' lattice.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np

Point = tuple[float, float]
Box = tuple[float, float, float, float]  # x_min, x_max, y_min, y_max

FIELD_LAYOUT = {"M": "controlled", "S": "controlled", "N": "natural"}
# Free gap between neighbouring start discs on the densest lattices (the dense lattice's 0.32 m
# is two 0.15 m radii and this).
CROWD_GAP_M = 0.02


@dataclass(frozen=True)
class Jet:
    """An air inlet: the fan head or a door/window opening, blowing along ``axis_rad``."""

    name: str
    at: Point
    axis_rad: float


@dataclass(frozen=True)
class Layout:
    name: str
    x_m: float
    y_m: float
    source: Point
    start_heading_rad: float
    starts: tuple[Point, ...]
    ends: tuple[Point, ...]
    start_zone: Box
    end_zones: tuple[Box, ...]
    jets: tuple[Jet, ...]
    extra_ends: tuple[Point, ...]
    start_pitch_m: float
    end_pitch_m: float
    grid_pitch_m: float
    wall_margin_m: float
    source_keepout_m: float

    def robot_points(
        self, n: int, robot_radius_m: float | None = None
    ) -> tuple[list[Point], list[Point]]:
        """Start and end points of robots 0..n-1 (see the module docstring); ``robot_radius_m``
        (default: the paper's robot) lets a crowd of smaller robots stand closer."""
        return _derive(self, n, robot_radius_m)


@cache
def _load() -> dict[str, object]:
    text = resources.files("services.world_sim").joinpath("layouts.toml").read_text("utf-8")
    return tomllib.loads(text)


def _pt(value: object) -> Point:
    seq = list(value)  # type: ignore[call-overload]
    return (float(seq[0]), float(seq[1]))


def _box(value: object) -> Box:
    seq = [float(v) for v in value]  # type: ignore[attr-defined]
    return (seq[0], seq[1], seq[2], seq[3])


def layout_for_field(field_name: str) -> Layout:
    if field_name not in FIELD_LAYOUT:
        raise ValueError(f"unknown field {field_name!r}; valid: {', '.join(FIELD_LAYOUT)}")
    return load_layout(FIELD_LAYOUT[field_name])


@cache
def load_layout(name: str) -> Layout:
    data = _load()
    arena: dict[str, float] = data["arena"]  # type: ignore[assignment]
    layouts: dict[str, dict[str, object]] = data["layout"]  # type: ignore[assignment]
    if name not in layouts:
        raise ValueError(f"unknown layout {name!r}; valid: {', '.join(layouts)}")
    d = layouts[name]
    jets = tuple(
        Jet(str(j["name"]), _pt(j["at"]), math.radians(float(j["axis_deg"])))
        for j in d["jets"]  # type: ignore[attr-defined]
    )
    return Layout(
        name=name,
        x_m=float(arena["x_m"]),
        y_m=float(arena["y_m"]),
        source=_pt(d["source"]),
        start_heading_rad=math.radians(float(d["start_heading_deg"])),  # type: ignore[arg-type]
        starts=tuple(_pt(p) for p in d["starts"]),  # type: ignore[attr-defined]
        ends=tuple(_pt(p) for p in d["ends"]),  # type: ignore[attr-defined]
        start_zone=_box(d["start_zone"]),
        end_zones=tuple(_box(b) for b in d["end_zones"]),  # type: ignore[attr-defined]
        jets=jets,
        extra_ends=tuple(_pt(p) for p in d.get("extra_ends", [])),  # type: ignore[attr-defined]
        start_pitch_m=float(arena["start_pitch_m"]),
        end_pitch_m=float(arena["end_pitch_m"]),
        grid_pitch_m=float(arena["grid_pitch_m"]),
        wall_margin_m=float(arena["wall_margin_m"]),
        source_keepout_m=float(arena["source_keepout_m"]),
    )


def _inside(p: Point, box: Box) -> bool:
    return box[0] <= p[0] <= box[1] and box[2] <= p[1] <= box[3]


def _lattice(lay: Layout, pitch: float, anchor: Point) -> list[Point]:
    """Lattice nodes of ``pitch`` inside the wall margin, one of them at ``anchor``."""
    m = lay.wall_margin_m
    x0, y0 = anchor
    i_lo, i_hi = math.ceil((m - x0) / pitch), math.floor((lay.x_m - m - x0) / pitch)
    j_lo, j_hi = math.ceil((m - y0) / pitch), math.floor((lay.y_m - m - y0) / pitch)
    return [
        (round(x0 + i * pitch, 6), round(y0 + j * pitch, 6))
        for i in range(i_lo, i_hi + 1)
        for j in range(j_lo, j_hi + 1)
    ]


def _clear(p: Point, chosen: list[Point], pitch: float) -> bool:
    return all(math.dist(p, q) >= pitch - 1e-9 for q in chosen)


def _by_distance(nodes: list[Point], centre: Point) -> list[Point]:
    return sorted(nodes, key=lambda p: (round(math.dist(p, centre), 9), p[0], p[1]))


def _derive(lay: Layout, n: int, radius_m: float | None) -> tuple[list[Point], list[Point]]:
    sz = lay.start_zone
    centre = ((sz[0] + sz[1]) / 2, (sz[2] + sz[3]) / 2)

    def in_end_zone(p: Point) -> bool:
        return any(_inside(p, b) for b in lay.end_zones)

    def ordered(nodes: list[Point]) -> list[Point]:
        ok = [p for p in nodes if math.dist(p, lay.source) >= lay.source_keepout_m]
        inner = _by_distance([p for p in ok if _inside(p, sz)], centre)
        outer = _by_distance([p for p in ok if not _inside(p, sz) and not in_end_zone(p)], centre)
        last = _by_distance([p for p in ok if not _inside(p, sz) and in_end_zone(p)], centre)
        return inner + outer + last

    fixed_ends = list(lay.ends[:n]) + list(lay.extra_ends[: max(n - len(lay.ends), 0)])
    lattices = [(lay.start_pitch_m, lay.starts[0]), (lay.grid_pitch_m, (sz[0], sz[2]))]
    crowd_pitch = None if radius_m is None else round(2.0 * radius_m + CROWD_GAP_M, 6)
    if crowd_pitch is not None and crowd_pitch < lay.grid_pitch_m:
        lattices.append((crowd_pitch, (sz[0], sz[2])))
    for pitch, anchor in lattices:
        if pitch <= lay.grid_pitch_m:  # a dense crowd: the wall row would cost lattice nodes
            fixed_ends = list(lay.ends[:n])
        starts = list(lay.starts[:n])
        for p in ordered(_lattice(lay, pitch, anchor)):
            if len(starts) >= n:
                break
            if _clear(p, starts + fixed_ends, pitch):
                starts.append(p)
        if len(starts) >= n:
            break
    if len(starts) < n:
        size = "the paper's robots" if radius_m is None else f"robots of radius {radius_m} m"
        raise ValueError(
            f"layout {lay.name} has room for {len(starts)} {size}, not {n}; smaller robots "
            f"(world parameter robot_radius_m) stand closer"
        )
    ends = fixed_ends[:n]
    pitch = lay.end_pitch_m
    queues = [
        _by_distance(
            [p for p in _lattice(lay, pitch, (b[0], b[2])) if _inside(p, b)],
            ((b[0] + b[1]) / 2, (b[2] + b[3]) / 2),
        )
        for b in lay.end_zones
    ]
    z = 0
    while len(ends) < n and any(queues):
        queue = queues[z % len(queues)]
        z += 1
        while queue:
            p = queue.pop(0)
            if _clear(p, starts + ends, pitch):
                ends.append(p)
                break
    while len(ends) < n:
        ends.append(starts[len(ends)])
    return starts, ends


def min_separation(points: list[Point]) -> float:
    """Smallest distance between two points (inf for fewer than two)."""
    if len(points) < 2:
        return math.inf
    a = np.asarray(points)
    d = np.hypot(a[:, None, 0] - a[None, :, 0], a[:, None, 1] - a[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return float(d.min())
