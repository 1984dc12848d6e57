"""SQLite persistence of runs: finished results, and the records of runs still under way.

Two uses, one file format:
- a campaign writes each finished ``RunResult`` as it comes in (``put_result``), so an interrupted
  campaign resumes where it stopped and figures can be redrawn later;
- the tracker service writes a run's announcement, truth frames and robot records as they arrive
  (``begin``, ``add_truth``, ``add_record``) and assembles the result at the run's end (``end``), so
  a tracker restart loses nothing already received.

A truth frame is stored as the bytes that arrived (its wire msgpack, validated by ``decode`` on
arrival; a BLOB), not re-encoded: the tracker's largest Python cost per cycle was turning every
frame into JSON and, at the run's end, parsing each one back through pydantic
(docs/performance.md section 8). The run's trajectory is then read from those bytes by
``_StoredFrame``, a msgspec Struct holding only the fields a trajectory keeps. Frames stored as
``TruthFrame`` JSON (TEXT: databases written before, or a frame handed over without its bytes)
are read as before, so an old database's runs under way still end whole.

WAL journal: readers (queries) never block the writer. The caller decides when to ``commit``.
"""

from __future__ import annotations

import collections
import json
import sqlite3
from pathlib import Path
from typing import Any

import msgspec

from protocol.codec import decode
from protocol.messages import (
    BehaviourEvent,
    Collision,
    RobotDropped,
    RunEnded,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from services.runtime.files import follow_umask
from services.tracker.metrics import with_source_distances
from services.tracker.records import RunResult, TrajectoryBuilder

RECENT_RESULTS = 16  # results kept in memory as JSON for the queries that follow their end

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run TEXT PRIMARY KEY,
    campaign TEXT NOT NULL DEFAULT '',
    status TEXT NOT NULL,            -- 'running' | 'ended'
    field TEXT, method TEXT, seed INTEGER,
    started TEXT,                    -- RunStarted JSON
    result TEXT,                     -- RunResult JSON once ended
    transport TEXT NOT NULL DEFAULT 'inproc'
);
CREATE TABLE IF NOT EXISTS truth (
    run TEXT NOT NULL, k INTEGER NOT NULL,
    frame TEXT NOT NULL,             -- the wire msgpack (BLOB), or TruthFrame JSON (TEXT, before)
    PRIMARY KEY (run, k)
);
CREATE TABLE IF NOT EXISTS records (
    run TEXT NOT NULL, kind TEXT NOT NULL, robot INTEGER NOT NULL, seq INTEGER NOT NULL,
    body TEXT NOT NULL,
    PRIMARY KEY (run, kind, robot, seq)
);
"""


class RunStore:
    """Runs in one SQLite file (``":memory:"`` for tests)."""

    def __init__(self, path: str | Path) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path), check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        if str(path) != ":memory:":
            follow_umask(Path(path))  # a secured deployment's file stays private
        self._db.executescript(_SCHEMA)
        self._db.commit()
        # The JSON of the last results stored, as ``to_json`` gave it: the tracker is asked for
        # a run's result (``tracker/run/<run>``) just after it finalised the run, and parsing
        # the stored text back through the models to dump it again cost as much CPU as storing
        # the run's frames (docs/performance.md section 8).
        self._recent: collections.OrderedDict[str, dict[str, Any]] = collections.OrderedDict()
        # The paths of the runs begun by this process, built as their frames are stored: the
        # end then reads no frame back. Reading 1,200 frames back was most of the 40-60 ms a
        # run's end took in a live tracker, between one run and the next of a campaign
        # (docs/performance.md, section 8.4). A run begun before a restart, or with frames
        # stored before its announcement, is read back as before (``end`` counts the rows).
        self._paths: dict[str, TrajectoryBuilder] = {}

    def close(self) -> None:
        self._db.commit()
        self._db.close()

    def commit(self) -> None:
        self._db.commit()

    # -- finished results -------------------------------------------------------------------
    def put_result(self, result: RunResult, campaign: str = "") -> None:
        req = result.request
        data = result.to_json()
        self._db.execute(
            "INSERT OR REPLACE INTO runs(run, campaign, status, field, method, seed, started, result,"
            " transport) VALUES (?, ?, 'ended', ?, ?, ?, ?, ?, ?)",
            (
                req.run,
                campaign,
                req.field,
                req.method,
                req.seed,
                result.started.model_dump_json(),
                json.dumps(data),
                result.transport,
            ),
        )
        self._db.execute("DELETE FROM truth WHERE run = ?", (req.run,))
        self._db.execute("DELETE FROM records WHERE run = ?", (req.run,))
        self._db.commit()
        self._recent[req.run] = data
        self._recent.move_to_end(req.run)
        while len(self._recent) > RECENT_RESULTS:
            self._recent.popitem(last=False)

    def get_result(self, run: str) -> RunResult | None:
        row = self._db.execute(
            "SELECT result FROM runs WHERE run = ? AND status = 'ended'", (run,)
        ).fetchone()
        return RunResult.from_json(json.loads(row[0])) if row and row[0] else None

    def result_json(self, run: str) -> dict[str, Any] | None:
        """``get_result(run).to_json()``, from memory for the last results stored (the caller
        must not change it: it is the one kept)."""
        data = self._recent.get(run)
        if data is not None:
            return data
        result = self.get_result(run)
        return result.to_json() if result is not None else None

    def results(self, prefix: str = "", campaign: str | None = None) -> list[RunResult]:
        sql = "SELECT result FROM runs WHERE status = 'ended' AND run LIKE ? ESCAPE '\\'"
        args: list[Any] = [_like_prefix(prefix)]
        if campaign is not None:
            sql += " AND campaign = ?"
            args.append(campaign)
        rows = self._db.execute(sql + " ORDER BY run", args).fetchall()
        return [RunResult.from_json(json.loads(r[0])) for r in rows]

    def runs(self, prefix: str = "") -> list[dict[str, Any]]:
        # truth / records: what has been received of a run under way (0 once it has ended).
        rows = self._db.execute(
            "SELECT run, campaign, status, field, method, seed, transport,"
            " (SELECT COUNT(*) FROM truth t WHERE t.run = runs.run),"
            " (SELECT COUNT(*) FROM records r WHERE r.run = runs.run) FROM runs"
            " WHERE run LIKE ? ESCAPE '\\' ORDER BY run",
            (_like_prefix(prefix),),
        ).fetchall()
        keys = (
            "run",
            "campaign",
            "status",
            "field",
            "method",
            "seed",
            "transport",
            "truth",
            "records",
        )
        return [dict(zip(keys, r, strict=True)) for r in rows]

    # -- runs under way (the tracker service) -----------------------------------------------
    def begin(self, started: RunStarted, campaign: str = "", transport: str = "zenoh") -> None:
        # A run id announced again is a new run of that name (a rerun). An ended run left no
        # truth or records behind (``put_result`` cleared them), so whatever is there now is the
        # new run's and stays; a run announced again while under way (its simulator restarted)
        # starts over.
        req = started.request
        self._recent.pop(req.run, None)  # its result, if it had one, is no longer the run's
        if self.status(req.run) == "running":
            self._db.execute("DELETE FROM truth WHERE run = ?", (req.run,))
            self._db.execute("DELETE FROM records WHERE run = ?", (req.run,))
        self._paths[req.run] = TrajectoryBuilder()
        self._db.execute(
            "INSERT OR REPLACE INTO runs(run, campaign, status, field, method, seed, started, transport)"
            " VALUES (?, ?, 'running', ?, ?, ?, ?, ?)",
            (
                req.run,
                campaign,
                req.field,
                req.method,
                req.seed,
                started.model_dump_json(),
                transport,
            ),
        )

    def status(self, run: str) -> str | None:
        row = self._db.execute("SELECT status FROM runs WHERE run = ?", (run,)).fetchone()
        return str(row[0]) if row else None

    def running(self) -> list[RunStarted]:
        rows = self._db.execute("SELECT started FROM runs WHERE status = 'running'").fetchall()
        return [RunStarted.model_validate_json(r[0]) for r in rows]

    def last_truth(self, run: str) -> TruthFrame | None:
        row = self._db.execute(
            "SELECT frame FROM truth WHERE run = ? ORDER BY k DESC LIMIT 1", (run,)
        ).fetchone()
        return _frame(row[0]) if row else None

    def add_truth(self, frame: TruthFrame, wire: bytes | None = None) -> None:
        """Keep a frame: ``wire``, the bytes it was decoded from, as they are; without them
        (the frame was made here), its JSON."""
        if wire is not None:
            self.add_wire_truth(frame.run, frame.k, wire)
            return
        self._keep_truth(frame.run, frame.k, frame.model_dump_json())

    def add_wire_truth(self, run: str, k: int, wire: bytes) -> None:
        """Keep a frame as its wire bytes, which ``decode`` (or its compiled path) took as a
        ``TruthFrame`` of ``run`` at cycle ``k``."""
        self._keep_truth(run, k, bytes(wire))

    def _keep_truth(self, run: str, k: int, body: bytes | str) -> None:
        """The frame's row, and its points in the run's path as ``end`` would read them back:
        only a row that was new (the first delivery of a cycle is the one kept)."""
        cur = self._db.execute(
            "INSERT OR IGNORE INTO truth(run, k, frame) VALUES (?, ?, ?)", (run, k, body)
        )
        if cur.rowcount and (path := self._paths.get(run)) is not None:
            _add_stored(path, body)

    def add_record(self, rec: TrackOutRecord | BehaviourEvent | RobotDropped) -> None:
        # seq makes a duplicate delivery idempotent: a Track-Out by its index, an event by its cycle.
        seq = rec.index if isinstance(rec, TrackOutRecord) else rec.k
        self._db.execute(
            "INSERT OR IGNORE INTO records(run, kind, robot, seq, body) VALUES (?, ?, ?, ?, ?)",
            (rec.run, rec.kind, rec.robot, seq, rec.model_dump_json()),
        )

    def end(self, ended: RunEnded, wall_s: float = 0.0) -> RunResult | None:
        """Assemble the result of a run under way from what was stored, and keep it."""
        row = self._db.execute(
            "SELECT started, campaign, transport FROM runs WHERE run = ?", (ended.run,)
        ).fetchone()
        if row is None or row[0] is None:
            return None
        started = RunStarted.model_validate_json(row[0])
        traj = self._paths.pop(ended.run, None)
        (stored,) = self._db.execute(
            "SELECT COUNT(*) FROM truth WHERE run = ?", (ended.run,)
        ).fetchone()
        if traj is None or len(traj) != stored:
            traj = TrajectoryBuilder()
            for (body,) in self._db.execute(
                "SELECT frame FROM truth WHERE run = ? ORDER BY k", (ended.run,)
            ):
                _add_stored(traj, body)
        recs = self._db.execute(
            "SELECT kind, body FROM records WHERE run = ? ORDER BY kind, robot, seq", (ended.run,)
        ).fetchall()
        result = RunResult(
            request=started.request,
            started=started,
            trackouts=tuple(
                with_source_distances(TrackOutRecord.model_validate_json(b), started.source)
                for k, b in recs
                if k == "trackout"
            ),
            events=tuple(
                BehaviourEvent.model_validate_json(b) for k, b in recs if k == "behaviour"
            ),
            dropped=tuple(
                RobotDropped.model_validate_json(b) for k, b in recs if k == "robot_dropped"
            ),
            trajectory=traj.build(),
            collisions=tuple(traj.collisions),
            ended=ended,
            wall_s=wall_s,
            transport=str(row[2]),
        ).sorted()
        self.put_result(result, campaign=str(row[1]))
        return result


class _StoredPoint(msgspec.Struct):
    """What a trajectory keeps of a ``RobotTruth`` (the other fields are skipped unread)."""

    robot: int
    x: float
    y: float


class _StoredFrame(msgspec.Struct):
    """What a trajectory keeps of a ``TruthFrame``'s wire map. The bytes passed ``decode`` when
    they arrived, so reading them back needs no second validation: only the types, which are the
    models' own (an int where a float is declared becomes that float, as pydantic makes it;
    tests/unit/tracker/test_records_store.py checks the fields against the models)."""

    k: int
    robots: list[_StoredPoint]
    collisions: list[dict[str, Any]] = []  # msgspec copies an empty default per instance


_READ_FRAME = msgspec.msgpack.Decoder(_StoredFrame)


def _frame(body: bytes | str) -> TruthFrame:
    """A stored frame as the message it was."""
    if isinstance(body, str):
        return TruthFrame.model_validate_json(body)
    return decode(body, expect=(TruthFrame,))


def _add_stored(traj: TrajectoryBuilder, body: bytes | str) -> None:
    if isinstance(body, str):
        traj.add(TruthFrame.model_validate_json(body))
        return
    try:
        f = _READ_FRAME.decode(body)
    except (msgspec.DecodeError, msgspec.ValidationError):
        traj.add(_frame(body))  # cannot happen for bytes that passed decode; its error if so
        return
    traj.add_points(
        f.k,
        {r.robot: (r.x, r.y) for r in f.robots},
        [Collision.model_validate(c) for c in f.collisions],
    )


def _like_prefix(prefix: str) -> str:
    escaped = prefix.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return escaped + "%"
