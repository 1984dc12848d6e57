"""The tracker service's core: runs assembled from bus messages, persisted, and queried.

No bus, no decoding, no clock: the shell (``service.py``) decodes messages and hands them here
(a truth frame with the bytes it came in, which the store keeps), and decides *when* a run that
has ended is finalised. A run's end message comes from the simulator while the robots' last
records (a Track-Out cut by the end) may still be on their way, so the shell finalises a run
``grace_s`` after its end; records that arrive before that are part of it.

Queries (``protocol.keys.TrackerQuery``, parsed from ``<root>/v1/tracker/...``; replies are plain
maps for msgpack):
- ``runs`` or ``runs/<prefix>``: every run known, with its status;
- ``run/<run>``: the whole RunResult of an ended run (the same JSON as ``run.json``);
- ``metrics/<run>``: the summary.json cell of that one run;
- ``summary/<prefix>``: summary.json cells over the ended runs whose id starts with the prefix,
  one cell per field, method and settings.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, Literal

from protocol.keys import TrackerQuery, TrackerRun, TrackerRuns, TrackerSummary
from protocol.messages import (
    BehaviourEvent,
    RobotDropped,
    RobotFinished,
    RunEnded,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from services.tracker import VERSION
from services.tracker.metrics import cell_summary
from services.tracker.records import RunResult
from services.tracker.storage import RunStore


class Collector:
    def __init__(self, store: RunStore) -> None:
        self.store = store
        self.pending_end: dict[str, RunEnded] = {}  # ended, not yet finalised
        # Robots of each announced run, and those whose agent said it published its last record
        # (``RobotFinished``): a run whose robots have all finished closes without the grace.
        self.robots: dict[str, set[int]] = {}
        self.finished: dict[str, set[int]] = {}
        self.counts = {"announce": 0, "truth": 0, "event": 0, "end": 0, "finalised": 0}

    # -- inputs -----------------------------------------------------------------------------
    def on_announce(self, started: RunStarted) -> None:
        self.counts["announce"] += 1
        self.robots[started.run] = {r.robot for r in started.robots}
        self.finished[started.run] = set()
        self.store.begin(started, transport="zenoh")

    def on_truth(self, msg: TruthFrame | RobotDropped, wire: bytes | None = None) -> None:
        """``wire``: the bytes ``msg`` was decoded from, kept as they are (storage.py)."""
        self.counts["truth"] += 1
        if isinstance(msg, TruthFrame):
            self.store.add_truth(msg, wire)
        else:
            self.store.add_record(msg)

    def on_wire_truth(self, run: str, k: int, wire: bytes) -> None:
        """A truth frame known by its bytes (validated by the shell) and its run and cycle."""
        self.counts["truth"] += 1
        self.store.add_wire_truth(run, k, wire)

    def on_event(self, msg: BehaviourEvent | TrackOutRecord) -> None:
        self.counts["event"] += 1
        self.store.add_record(msg)

    def on_finished(self, msg: RobotFinished) -> None:
        # Only for runs announced and not yet closed (a late one, or one of a run this tracker
        # did not see start, changes nothing: the grace period closes those).
        if msg.run in self.finished:
            self.finished[msg.run].add(msg.robot)

    def complete(self, run: str) -> bool:
        """The run has ended and every robot not dropped has finished: nothing more will come."""
        ended = self.pending_end.get(run)
        robots = self.robots.get(run)
        if ended is None or robots is None:
            return False
        return robots - set(ended.dropped) <= self.finished.get(run, set())

    def on_end(self, ended: RunEnded) -> bool:
        """Note the end; True if the shell should schedule ``finalise`` (first time only)."""
        self.counts["end"] += 1
        if ended.run in self.pending_end or self.store.status(ended.run) == "ended":
            return False
        self.pending_end[ended.run] = ended
        return True

    def finalise(self, run: str) -> RunResult | None:
        ended = self.pending_end.pop(run, None)
        if ended is None:
            return None
        self.robots.pop(run, None)
        self.finished.pop(run, None)
        result = self.store.end(ended)
        self.store.commit()
        if result is not None:
            self.counts["finalised"] += 1
        return result

    def close_lost(
        self, run: str, detail: str, reason: Literal["error", "aborted"] = "error"
    ) -> RunResult | None:
        """A run recorded as under way whose simulator no longer runs it (its end passed while
        the tracker was down: "error"; its simulator died mid-run: "aborted"): close it with
        what was received."""
        last = self.store.last_truth(run)
        k, t_s = (last.k, last.t_s) if last is not None else (0, 0.0)
        self.pending_end[run] = RunEnded(run=run, k=k, t_s=t_s, reason=reason, detail=detail)
        return self.finalise(run)

    def orphaned(self, sim: str, active: set[str]) -> list[str]:
        """Runs of simulator ``sim`` recorded as under way (announced, no end heard) that ``sim``
        does not list among the runs it runs (``active``; empty when it is gone): lost with it."""
        return sorted(
            s.run
            for s in self.store.running()
            if s.sim == sim and s.run not in active and s.run not in self.pending_end
        )

    def recover(self) -> list[str]:
        """After a restart: runs that were under way (their end may still come)."""
        return [s.run for s in self.store.running()]

    # -- queries ----------------------------------------------------------------------------
    def answer(self, query: TrackerQuery) -> dict[str, Any]:
        """Answer one tracker query (parsed from its key by ``Keys.parse_tracker_query``)."""
        if isinstance(query, TrackerRuns):
            return {"runs": self.store.runs(query.prefix)}
        if isinstance(query, TrackerSummary):
            return summary_of(self.store.results(query.prefix))
        run = query.run
        if isinstance(query, TrackerRun):
            data = self.store.result_json(run)
            if data is not None:
                return {"run": run, "status": "ended", "result": data}
            result = None
        else:
            result = self.store.get_result(run)
        if result is None:
            status = self.store.status(run)
            return {
                "run": run,
                "status": "ending" if run in self.pending_end else status or "unknown",
            }
        m = result.metrics()
        return {
            "run": run,
            "status": "ended",
            "cell": cell_summary(
                result.request.field, result.request.method, [m], seed=result.request.seed
            ),
        }


def summary_of(results: Sequence[RunResult], seed: int = 0) -> dict[str, Any]:
    """Cells over runs grouped by field, method and settings (what a campaign's cell holds)."""
    groups: dict[str, list[RunResult]] = {}
    for r in results:
        req = r.request
        key = json.dumps(
            [req.field, req.method, req.params, req.world, req.n_robots], sort_keys=True
        )
        groups.setdefault(key, []).append(r)
    cells = []
    for rs in groups.values():
        req = rs[0].request
        cell = cell_summary(req.field, req.method, [r.metrics() for r in rs], seed=seed)
        cells.append({**cell, "params": dict(req.params), "world": dict(req.world)})
    return {"cells": cells, "version": VERSION}
