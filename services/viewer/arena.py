"""The static part of a run's picture: walls, inlets, source, start and end points (JSON-ready).

Everything here comes from the run's announcement (``RunStarted``: request, source, each robot's
start and end point) and the layout data the world uses (``services/world_sim/layouts.toml``:
the arena's size and the air inlets), so the page draws exactly the lab the run ran in.
"""

from __future__ import annotations

from typing import Any

from protocol.messages import RunStarted
from services.world_sim.layout import layout_for_field


def arena_of(started: RunStarted) -> dict[str, Any]:
    req = started.request
    layout = layout_for_field(req.field)
    return {
        "run": started.run,
        "field": req.field,
        "method": req.method,
        "seed": req.seed,
        "clock": req.clock,
        "n_robots": req.n_robots,
        "time_limit_s": req.time_limit_s,
        "cycle_s": started.cycle_s,
        "vt_db": started.vt_db,
        "x_m": layout.x_m,
        "y_m": layout.y_m,
        "start_heading_rad": layout.start_heading_rad,
        "source": [started.source_at.x, started.source_at.y],
        "jets": [{"name": j.name, "at": list(j.at), "axis_rad": j.axis_rad} for j in layout.jets],
        "robots": [
            {"id": r.robot, "start": [r.start.x, r.start.y], "end": [r.end.x, r.end.y]}
            for r in started.robots
        ],
    }
