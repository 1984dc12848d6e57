"""A recorded run as an MCAP file with Foxglove's schemas (``cpt export RUN --mcap FILE``).

Built from the tracker's record of the run (``RunResult.to_json()``), the same data the replay
uses, so it opens in Foxglove as the viewer replays it. Log times are simulated time
(``k * cycle_s`` from 0), JSON messages with JSON Schema schemas (``foxglove.py``). Topics:

- ``/arena`` (SceneUpdate, once): walls, inlets, source, start and end points;
- ``/robots`` (SceneUpdate, every recorded cycle): each robot as a cylinder coloured by its
  behaviour, with a heading arrow and its id;
- ``/robot/<i>/pose`` (PoseInFrame, every recorded cycle): each robot's pose;
- ``/trackouts`` (SceneUpdate, at each Track-Out's end): start -> end coloured by outcome, the
  heading chosen at the start;
- ``/vts`` (SceneUpdate, as the run stored them): the run's VTs, coloured by Q where known;
- ``/plume`` (Grid, every ``plume_every`` cycles): the concentration levels (0-255, log scale as
  ``protocol.scene.PlumeFrame``), recomputed from the run's seed (``world_sim/plume_frame.py``);
- ``/wind`` (SceneUpdate, with each plume frame): wind arrows on the coarse grid.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

from mcap.writer import Writer

from services.viewer import foxglove as fx
from services.viewer.replay import replay_of, replay_plume

BEHAVIOUR_RGB = {
    "wait": "#9aa0a6",
    "track_in": "#1f77b4",
    "track_out": "#ff7f0e",
    "reacquire": "#9467bd",
    "home": "#2ca02c",
    "done": "#1b7a1b",
}
OUTCOME_RGB = {"success": "#2ca02c", "failure": "#d62728", "cut": "#8c8c8c"}
ROBOT_DIAMETER_M = 0.3


def _q_rgb(q: float | None, lo: float, hi: float) -> str:
    """Blue (low Q) to red (high Q); grey where Q is not known."""
    if q is None:
        return "#5a5a5a"
    t = min(1.0, max(0.0, (q - lo) / max(hi - lo, 1e-9)))
    return f"#{round(40 + 200 * t):02x}{round(90 + 60 * (1 - abs(2 * t - 1))):02x}{round(220 - 190 * t):02x}"


class _Out:
    """One MCAP writer with a channel per topic. Messages are gathered, then written in log-time
    order (topics interleaved as they happened; stable within a topic)."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.pending: list[tuple[float, str, str, dict[str, Any]]] = []
        self.counts: Counter[str] = Counter()

    def put(self, topic: str, schema: str, t_s: float, message: dict[str, Any]) -> None:
        self.pending.append((t_s, topic, schema, message))

    def finish(self) -> None:
        w = Writer(self.stream)
        w.start(profile="", library="cpt-vtf viewer export")
        schemas = {
            name: w.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
            for name, schema in fx.SCHEMAS.items()
        }
        channels: dict[str, int] = {}
        for t_s, topic, schema, message in sorted(self.pending, key=lambda m: m[0]):
            if topic not in channels:
                channels[topic] = w.register_channel(
                    topic=topic, message_encoding="json", schema_id=schemas[schema]
                )
            ns = round(t_s * 1e9)
            w.add_message(
                channels[topic],
                log_time=ns,
                publish_time=ns,
                data=json.dumps(message, separators=(",", ":")).encode(),
                sequence=self.counts[topic],
            )
            self.counts[topic] += 1
        w.finish()  # type: ignore[no-untyped-call]


def _arena_update(arena: dict[str, Any]) -> dict[str, Any]:
    x, y = float(arena["x_m"]), float(arena["y_m"])
    ents = [
        fx.entity(
            0.0, "walls", lines=[fx.line([(0, 0), (x, 0), (x, y), (0, y), (0, 0)], "#3c3c3c", 0.05)]
        )
    ]
    for jet in arena["jets"]:
        jx, jy = jet["at"]
        ents.append(
            fx.entity(
                0.0,
                f"inlet_{jet['name']}",
                arrows=[fx.arrow(jx, jy, jet["axis_rad"], 0.5, "#2b7bb9")],
                texts=[fx.text(jx, jy, jet["name"], "#2b7bb9")],
            )
        )
    sx, sy = arena["source"]
    ents.append(
        fx.entity(
            0.0,
            "source",
            spheres=[fx.sphere(sx, sy, 0.15, "#c0392b")],
            texts=[fx.text(sx, sy, "source", "#c0392b")],
        )
    )
    for r in arena["robots"]:
        (ax, ay), (bx, by) = r["start"], r["end"]
        ents.append(fx.entity(0.0, f"start_{r['id']}", cubes=[fx.cube(ax, ay, 0.18, "#6b6b6b")]))
        ents.append(fx.entity(0.0, f"end_{r['id']}", cubes=[fx.cube(bx, by, 0.18, "#2ca02c")]))
    return {"deletions": [], "entities": ents}


def _behaviour_at(changes: list[list[Any]], k: int) -> str:
    name = "wait"
    for kk, b in changes:
        if kk > k:
            break
        name = b
    return name


def export(
    result: dict[str, Any],
    path: Path,
    plume_every: int = 4,
    vts: list[dict[str, Any]] | None = None,
) -> dict[str, int]:
    """Write the run ``result`` (a tracker record) to ``path``; messages written per topic."""
    bundle = replay_of(result)
    cycle_s = float(bundle["cycle_s"])
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as stream:
        out = _Out(stream)
        out.put("/arena", "foxglove.SceneUpdate", 0.0, _arena_update(bundle["arena"]))
        for i, k in enumerate(bundle["ks"]):
            t = k * cycle_s
            ents = []
            for rid, pts in bundle["robots"].items():
                x, y, theta = pts[min(i, len(pts) - 1)]
                rgb = BEHAVIOUR_RGB.get(
                    _behaviour_at(bundle["behaviours"].get(rid, []), k), "#777777"
                )
                ents.append(
                    fx.entity(
                        t,
                        f"robot_{rid}",
                        cylinders=[fx.cylinder(x, y, ROBOT_DIAMETER_M, 0.1, rgb)],
                        arrows=[fx.arrow(x, y, theta, 0.35, "#111111")],
                        texts=[fx.text(x, y, rid)],
                    )
                )
                out.put(
                    f"/robot/{rid}/pose",
                    "foxglove.PoseInFrame",
                    t,
                    {"timestamp": fx.stamp(t), "frame_id": fx.FRAME, "pose": fx.pose(x, y, theta)},
                )
            out.put("/robots", "foxglove.SceneUpdate", t, {"deletions": [], "entities": ents})
        for to in bundle["trackouts"]:
            t = to["k_end"] * cycle_s
            (x0, y0), (x1, y1) = to["start"], to["end"]
            ent = fx.entity(
                t,
                f"trackout_{to['robot']}_{to['index']}",
                lines=[fx.line([(x0, y0), (x1, y1)], OUTCOME_RGB[to["outcome"]])],
                arrows=[fx.arrow(x0, y0, to["heading_rad"], 0.3, OUTCOME_RGB[to["outcome"]])],
            )
            out.put("/trackouts", "foxglove.SceneUpdate", t, {"deletions": [], "entities": [ent]})
        _put_vts(out, vts if vts is not None else bundle["vts"], cycle_s, int(bundle["ended"]["k"]))
        for f in replay_plume(result, plume_every):
            t = f.k * cycle_s
            corner = (f.x0_m - f.cell_m / 2, f.y0_m - f.cell_m / 2)
            out.put(
                "/plume",
                "foxglove.Grid",
                t,
                fx.grid(t, corner[0], corner[1], f.cell_m, f.nx, f.levels, "concentration_level"),
            )
            arrows = []
            for j in range(f.wind_ny):
                for ii in range(f.wind_nx):
                    u, v = f.wind_u[j * f.wind_nx + ii], f.wind_v[j * f.wind_nx + ii]
                    speed = math.hypot(u, v)
                    if speed > 0.02:
                        arrows.append(
                            fx.arrow(
                                f.wind_x0_m + ii * f.wind_cell_m,
                                f.wind_y0_m + j * f.wind_cell_m,
                                math.atan2(v, u),
                                min(0.45, 0.35 * speed),
                                "#466ea0",
                            )
                        )
            out.put(
                "/wind",
                "foxglove.SceneUpdate",
                t,
                {"deletions": [], "entities": [fx.entity(t, "wind", arrows=arrows)]},
            )
        out.finish()
    return dict(out.counts)


def _put_vts(out: _Out, vts: list[dict[str, Any]], cycle_s: float, last_k: int) -> None:
    """VTs with a known cycle appear then; VTs read from a store (no cycle) appear at the end."""
    qs = [v["q"] for v in vts if v.get("q") is not None]
    lo, hi = (min(qs), max(qs)) if qs else (0.0, 1.0)
    for n, v in enumerate(sorted(vts, key=lambda v: v.get("k", last_k))):
        t = int(v.get("k", last_k)) * cycle_s
        rgb = _q_rgb(v.get("q"), lo, hi)
        ent = fx.entity(
            t,
            f"vt_{n}",
            lines=[fx.line([(v["sx"], v["sy"]), (v["ex"], v["ey"])], rgb, 0.03, 0.8)],
            spheres=[fx.sphere(v["sx"], v["sy"], 0.06, rgb)],
        )
        out.put("/vts", "foxglove.SceneUpdate", t, {"deletions": [], "entities": [ent]})
