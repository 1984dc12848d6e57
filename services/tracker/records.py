"""What a finished run leaves behind (``RunResult``), the same whichever wiring ran it.

The in-process runner builds it directly; the tracker service assembles it from the bus (truth
frames, robot events, the end message). Everything the metrics, figures and reports need is here,
and it round-trips through plain JSON (``run.json``, the SQLite store, the tracker's replies).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from protocol.messages import (
    BehaviourEvent,
    Collision,
    RobotDropped,
    RunEnded,
    RunRequest,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from services.tracker.metrics import RunMetrics, run_metrics

MAX_TRAJECTORY_FRAMES = 4000  # a 600 s run has 1200 cycles; longer runs are decimated for plots


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Ground-truth robot paths, decimated: ``xy[robot]`` is a list of (x, y) at cycles ``k``."""

    k: tuple[int, ...] = ()
    xy: dict[int, tuple[tuple[float, float], ...]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "k": list(self.k),
            "xy": {str(r): [list(p) for p in pts] for r, pts in self.xy.items()},
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Trajectory:
        xy = {
            int(r): tuple((float(p[0]), float(p[1])) for p in pts) for r, pts in data["xy"].items()
        }
        return cls(k=tuple(int(k) for k in data["k"]), xy=xy)


class TrajectoryBuilder:
    """Collects truth frames (in any order, once each) into a ``Trajectory`` and the collisions."""

    def __init__(self) -> None:
        self._frames: dict[int, dict[int, tuple[float, float]]] = {}
        self.collisions: list[tuple[int, Collision]] = []

    def __len__(self) -> int:
        """The frames taken (each cycle once)."""
        return len(self._frames)

    def add(self, frame: TruthFrame) -> None:
        self.add_points(frame.k, {r.robot: (r.x, r.y) for r in frame.robots}, frame.collisions)

    def add_points(
        self, k: int, points: dict[int, tuple[float, float]], collisions: Iterable[Collision]
    ) -> None:
        """A frame as what the trajectory keeps of it: each robot's (x, y) and the collisions
        (the tracker reads these straight from a stored frame's bytes, storage.py)."""
        if k in self._frames:
            return  # a duplicate delivery
        self._frames[k] = points
        self.collisions.extend((k, c) for c in collisions)

    def build(self, max_frames: int = MAX_TRAJECTORY_FRAMES) -> Trajectory:
        ks = sorted(self._frames)
        stride = max(1, -(-len(ks) // max_frames))
        kept = ks[::stride]
        if ks and kept[-1] != ks[-1]:
            kept.append(ks[-1])  # always keep where the robots ended
        robots = sorted({r for k in kept for r in self._frames[k]})
        # A robot absent from a frame (dropped, or parked and no longer reported) keeps its last point.
        xy: dict[int, list[tuple[float, float]]] = {r: [] for r in robots}
        for k in kept:
            for r in robots:
                p = self._frames[k].get(r)
                if p is not None:
                    xy[r].append(p)
                elif xy[r]:
                    xy[r].append(xy[r][-1])
        return Trajectory(k=tuple(kept), xy={r: tuple(v) for r, v in xy.items()})


def _model_list(items: Iterable[Any]) -> list[dict[str, Any]]:
    return [m.model_dump(mode="json") for m in items]


@dataclass(frozen=True, slots=True)
class RunResult:
    """One finished run: its request and announcement, every record, the paths and the end."""

    request: RunRequest
    started: RunStarted
    trackouts: tuple[TrackOutRecord, ...]
    events: tuple[BehaviourEvent, ...]
    trajectory: Trajectory
    collisions: tuple[tuple[int, Collision], ...]
    ended: RunEnded
    dropped: tuple[RobotDropped, ...] = ()
    wall_s: float = 0.0  # not part of any metric: the wirings must agree on everything else
    transport: str = "inproc"

    @property
    def run(self) -> str:
        return self.request.run

    def metrics(self) -> RunMetrics:
        return run_metrics(
            self.request.run,
            self.request.seed,
            self.trackouts,
            collisions=len(self.collisions),
            end_reason=self.ended.reason,
        )

    def sorted(self) -> RunResult:
        """Records in a canonical order (robot, index / cycle), whatever order they arrived in."""
        return RunResult(
            request=self.request,
            started=self.started,
            trackouts=tuple(sorted(self.trackouts, key=lambda r: (r.robot, r.index))),
            events=tuple(sorted(self.events, key=lambda e: (e.k, e.robot))),
            trajectory=self.trajectory,
            collisions=tuple(sorted(self.collisions, key=lambda c: (c[0], c[1].a, c[1].b or -1))),
            ended=self.ended,
            dropped=self.dropped,
            wall_s=self.wall_s,
            transport=self.transport,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "request": self.request.model_dump(mode="json"),
            "started": self.started.model_dump(mode="json"),
            "ended": self.ended.model_dump(mode="json"),
            "wall_s": self.wall_s,
            "transport": self.transport,
            "trackouts": _model_list(self.trackouts),
            "events": _model_list(self.events),
            "dropped": _model_list(self.dropped),
            "collisions": [{"k": k, **c.model_dump(mode="json")} for k, c in self.collisions],
            "trajectory": self.trajectory.to_json(),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunResult:
        return cls(
            request=RunRequest.model_validate(data["request"]),
            started=RunStarted.model_validate(data["started"]),
            ended=RunEnded.model_validate(data["ended"]),
            wall_s=float(data.get("wall_s", 0.0)),
            transport=str(data.get("transport", "inproc")),
            trackouts=tuple(TrackOutRecord.model_validate(r) for r in data["trackouts"]),
            events=tuple(BehaviourEvent.model_validate(e) for e in data["events"]),
            dropped=tuple(RobotDropped.model_validate(d) for d in data.get("dropped", [])),
            collisions=tuple(
                (int(c["k"]), Collision.model_validate({k: v for k, v in c.items() if k != "k"}))
                for c in data["collisions"]
            ),
            trajectory=Trajectory.from_json(data["trajectory"]),
        )
