"""The viewer's core: one run's live picture, folded from bus messages into JSON-ready state.

Pure: no bus, no clock, no sockets. The shell (``service.py``) decodes each message of a run and
hands it here; each ``on_*`` returns the update to send to the run's watchers (a plain dict the
page understands, or None), and ``snapshot()`` is everything a page that connects now needs to
draw the run as it stands. Updates are self-contained where they can be (a truth update carries
every robot's pose and the live counts), so a watcher that drops some still draws the right
picture; one that drops too many gets a fresh snapshot instead (``clients.py``).

What each message becomes (docs/viewer.md):
- ``TruthFrame``: robots' poses, home flags, trail points, the cycle;
- ``BehaviourEvent``: a robot's behaviour colour; entering ``track_out`` opens a Track-Out
  (its start point and the robot's heading there);
- ``TrackOutRecord``: the Track-Out closed with its outcome, heading and end point; the counts;
- ``PlumeFrame``: the concentration grid and the wind arrows;
- a VT store dump: the run's VTs with their Q;
- ``RunEnded``: the end and its reason.
"""

from __future__ import annotations

import base64
import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from protocol.messages import (
    BehaviourEvent,
    RobotDropped,
    RunEnded,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from protocol.scene import PlumeFrame
from services.viewer.arena import arena_of

TRAIL_POINTS = 240  # trail length drawn per robot: 2 minutes of 0.5 s cycles


def heading_of(rec: TrackOutRecord) -> float:
    """The Track-Out's heading, theta = psi_L + pi + beta (design §3.4; BUS: its mean bias)."""
    return math.remainder(rec.psi_l_rad + math.pi + rec.bias_rad, 2.0 * math.pi)


def trackout_json(rec: TrackOutRecord) -> dict[str, Any]:
    return {
        "robot": rec.robot,
        "index": rec.index,
        "k_start": rec.k_start,
        "k_end": rec.k_end,
        "outcome": rec.outcome,
        "start": [rec.start.x, rec.start.y],
        "end": [rec.end.x, rec.end.y],
        "heading_rad": heading_of(rec),
        "bias_rad": rec.bias_rad,
        "branch": rec.branch,
        "t_l": rec.t_l,
        "stored": rec.stored,
        "q_chosen": rec.q_chosen,
    }


def plume_json(frame: PlumeFrame) -> dict[str, Any]:
    """A plume frame for the page: levels as base64 (one byte per cell), winds as lists."""
    return {
        "k": frame.k,
        "t_s": frame.t_s,
        "x0": frame.x0_m,
        "y0": frame.y0_m,
        "cell": frame.cell_m,
        "nx": frame.nx,
        "ny": frame.ny,
        "levels": base64.b64encode(frame.levels).decode("ascii"),
        "c_floor": frame.c_floor_ppm,
        "c_max": frame.c_max_ppm,
        "c_peak": frame.c_peak_ppm,
        "n_puffs": frame.n_puffs,
        "wind": {
            "x0": frame.wind_x0_m,
            "y0": frame.wind_y0_m,
            "cell": frame.wind_cell_m,
            "nx": frame.wind_nx,
            "ny": frame.wind_ny,
            "u": frame.wind_u,
            "v": frame.wind_v,
        },
    }


def counts_of(trackouts: Iterable[dict[str, Any]], open_now: int = 0) -> dict[str, Any]:
    """Live counts as the tracker's metrics define them: cut Track-Outs never count in sr."""
    done = [t for t in trackouts if t["outcome"] != "cut"]
    wins = sum(1 for t in done if t["outcome"] == "success")
    return {
        "trackouts": len(done),
        "successes": wins,
        "sr": wins / len(done) if done else None,
        "cut": sum(1 for t in trackouts if t["outcome"] == "cut"),
        "open": open_now,
    }


@dataclass
class RobotView:
    x: float
    y: float
    theta: float
    behaviour: str = "wait"
    home: bool = False
    dropped: bool = False
    trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL_POINTS))

    def json(self) -> dict[str, Any]:
        return {
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "behaviour": self.behaviour,
            "home": self.home,
            "dropped": self.dropped,
        }


class RunScene:
    """One run as watchers see it, from its announcement on."""

    def __init__(self, started: RunStarted) -> None:
        self.arena = arena_of(started)
        self.run = started.run
        self.k = 0
        self.t_s = 0.0
        self.robots: dict[int, RobotView] = {}
        self.trackouts: list[dict[str, Any]] = []
        self._seen: set[tuple[int, int]] = set()  # (robot, index): a duplicate delivery counts once
        self.open: dict[int, dict[str, Any]] = {}  # robot -> the Track-Out under way
        self.plume: dict[str, Any] | None = None
        self.vts: list[dict[str, Any]] = []
        self.ended: dict[str, Any] | None = None
        heading = float(self.arena["start_heading_rad"])
        for r in started.robots:
            self.robots[r.robot] = RobotView(r.start.x, r.start.y, heading)

    # -- inputs -----------------------------------------------------------------------------
    def on_truth(self, msg: TruthFrame | RobotDropped) -> dict[str, Any] | None:
        if isinstance(msg, RobotDropped):
            view = self.robots.get(msg.robot)
            if view is not None:
                view.dropped = True
            return {"type": "dropped", "robot": msg.robot, "k": msg.k, "reason": msg.reason}
        if msg.k < self.k:
            return None  # an old frame arriving late: the picture has moved on
        self.k, self.t_s = msg.k, msg.t_s
        for r in msg.robots:
            view = self.robots.setdefault(r.robot, RobotView(r.x, r.y, r.theta))
            view.x, view.y, view.theta, view.home = r.x, r.y, r.theta, r.home
            view.trail.append((round(r.x, 3), round(r.y, 3)))
        return {
            "type": "truth",
            "k": msg.k,
            "t_s": msg.t_s,
            "robots": {str(r.robot): self.robots[r.robot].json() for r in msg.robots},
            "counts": self.counts(),
        }

    def on_event(self, msg: BehaviourEvent | TrackOutRecord) -> dict[str, Any] | None:
        if isinstance(msg, BehaviourEvent):
            view = self.robots.get(msg.robot)
            if view is not None:
                view.behaviour = msg.new
            out: dict[str, Any] = {
                "type": "behaviour",
                "robot": msg.robot,
                "k": msg.k,
                "old": msg.old,
                "new": msg.new,
            }
            if msg.new == "track_out":
                theta = view.theta if view is not None else 0.0
                self.open[msg.robot] = {
                    "robot": msg.robot,
                    "k_start": msg.k,
                    "start": [msg.x, msg.y],
                    "theta": theta,
                }
                out["open"] = self.open[msg.robot]
            out["counts"] = self.counts()
            return out
        if (msg.robot, msg.index) in self._seen:
            return None
        self._seen.add((msg.robot, msg.index))
        self.open.pop(msg.robot, None)
        rec = trackout_json(msg)
        self.trackouts.append(rec)
        return {"type": "trackout", "trackout": rec, "counts": self.counts()}

    def on_plume(self, frame: PlumeFrame) -> dict[str, Any] | None:
        if self.plume is not None and frame.k < self.plume["k"]:
            return None
        self.plume = plume_json(frame)
        return {"type": "plume", "plume": self.plume}

    def on_vts(self, vts: list[dict[str, Any]]) -> dict[str, Any] | None:
        """The run's VTs as read from the store: ``{"sx", "sy", "ex", "ey", "q", ...}`` each."""
        if vts == self.vts:
            return None
        self.vts = vts
        return {"type": "vts", "vts": vts}

    def on_end(self, msg: RunEnded) -> dict[str, Any]:
        self.ended = {"reason": msg.reason, "k": msg.k, "t_s": msg.t_s, "detail": msg.detail}
        return {"type": "end", "end": self.ended, "counts": self.counts()}

    # -- views ------------------------------------------------------------------------------
    def counts(self) -> dict[str, Any]:
        return counts_of(self.trackouts, len(self.open))

    def snapshot(self) -> dict[str, Any]:
        return {
            "type": "snapshot",
            "arena": self.arena,
            "k": self.k,
            "t_s": self.t_s,
            "robots": {str(i): v.json() for i, v in self.robots.items()},
            "trails": {str(i): [list(p) for p in v.trail] for i, v in self.robots.items()},
            "trackouts": self.trackouts,
            "open": list(self.open.values()),
            "counts": self.counts(),
            "plume": self.plume,
            "vts": self.vts,
            "ended": self.ended,
        }
