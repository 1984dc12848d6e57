"""A recorded run as the page replays it: one JSON bundle built from the tracker's record.

The tracker's ``run/<run>`` reply holds the run's request and announcement, its ground-truth
paths (``trajectory``: the robots' positions at cycles ``k``), its behaviour events, its
Track-Outs and its end. Headings are not in the record; a robot's heading at a cycle is the
direction it moves in next (kept while it stands still), which is what a viewer needs to draw
an arrow. The plume is not recorded either: it is recomputed from the request's seed, exactly
(``services/world_sim/plume_frame.py`` says why that is exact).
"""

from __future__ import annotations

import math
from typing import Any

from protocol.messages import RunStarted, TrackOutRecord
from protocol.scene import PlumeFrame
from services.viewer.arena import arena_of
from services.viewer.scene import counts_of, plume_json, trackout_json
from services.world_sim.plume_frame import DEFAULT_EVERY, replay_frames

_STILL_M = 1e-4  # a robot moving less than this in a cycle keeps its heading


def headings(points: list[tuple[float, float]], first: float) -> list[float]:
    """Heading (rad) at each point: towards the next point that differs, else the last one."""
    out: list[float] = []
    theta = first
    for i in range(len(points)):
        j = i + 1
        if j < len(points):
            dx, dy = points[j][0] - points[i][0], points[j][1] - points[i][1]
            if math.hypot(dx, dy) > _STILL_M:
                theta = math.atan2(dy, dx)
        out.append(theta)
    return out


def replay_of(result: dict[str, Any], plume: list[PlumeFrame] | None = None) -> dict[str, Any]:
    """The replay bundle of a tracker run record (``RunResult.to_json()``)."""
    started = RunStarted.model_validate(result["started"])
    arena = arena_of(started)
    traj = result["trajectory"]
    ks = [int(k) for k in traj["k"]]
    robots: dict[str, list[list[float]]] = {}
    for rid, pts in traj["xy"].items():
        xy = [(float(p[0]), float(p[1])) for p in pts]
        th = headings(xy, float(arena["start_heading_rad"]))
        robots[str(rid)] = [
            [round(x, 4), round(y, 4), round(t, 4)] for (x, y), t in zip(xy, th, strict=True)
        ]
    behaviours: dict[str, list[list[Any]]] = {str(r["id"]): [[0, "wait"]] for r in arena["robots"]}
    for e in sorted(result["events"], key=lambda e: (e["k"], e["robot"])):
        behaviours.setdefault(str(e["robot"]), []).append([e["k"], e["new"]])
    trackouts = [trackout_json(TrackOutRecord.model_validate(t)) for t in result["trackouts"]]
    trackouts.sort(key=lambda t: (t["k_end"], t["robot"]))
    # The VTs a run stored: a private database (VTF) is not on the bus, so each Track-Out
    # that pushed one stands for it (start -> end; its Q is the store's, not in the record).
    vts = [
        {
            "sx": t["start"][0],
            "sy": t["start"][1],
            "ex": t["end"][0],
            "ey": t["end"][1],
            "q": None,
            "k": t["k_end"],
            "robot": t["robot"],
        }
        for t in trackouts
        if t["stored"]
    ]
    ended = result["ended"]
    return {
        "type": "replay",
        "arena": arena,
        "ks": ks,
        "robots": robots,
        "behaviours": behaviours,
        "trackouts": trackouts,
        "vts": vts,
        "plume": [plume_json(f) for f in plume or []],
        "ended": {"reason": ended["reason"], "k": ended["k"], "t_s": ended["t_s"]},
        "counts": counts_of(trackouts),
        "cycle_s": started.cycle_s,
    }


def replay_plume(result: dict[str, Any], every: int = DEFAULT_EVERY) -> list[PlumeFrame]:
    """The run's plume frames, recomputed from its request (a few seconds for a 600 s run)."""
    started = RunStarted.model_validate(result["started"])
    return list(replay_frames(started.request, int(result["ended"]["k"]), every))
