"""The tracker's records, store and collector on synthetic runs (no world, no bus)."""

from __future__ import annotations

import json
import sqlite3
import typing
from pathlib import Path

import msgpack

from protocol.codec import decode, to_wire
from protocol.keys import TrackerMetrics, TrackerRun
from protocol.messages import (
    Collision,
    RobotFinished,
    RobotTruth,
    RunEnded,
    RunRequest,
    TruthFrame,
)
from services.tracker.collector import Collector
from services.tracker.records import RunResult, TrajectoryBuilder
from services.tracker.storage import RunStore, _StoredFrame, _StoredPoint

from .synthetic import fake_run


def _request() -> RunRequest:
    return RunRequest(
        run="t-M-bus-0", field="M", method="bus", seed=0, world={"fan_period_s": 48.0}
    )


def _frame(res: RunResult, i: int, collisions: list[Collision] | None = None) -> TruthFrame:
    """The truth frame of the run's ``i``-th trajectory point (its robots there, the rest 0)."""
    k = res.trajectory.k[i]
    robots = [
        RobotTruth(
            robot=r, x=pts[i][0], y=pts[i][1], theta=0.0, conc=0.0, gas=0.0, wind_u=0.0, wind_v=0.0
        )
        for r, pts in res.trajectory.xy.items()
    ]
    return TruthFrame(run=res.run, k=k, t_s=k * 0.5, robots=robots, collisions=collisions or [])


def test_run_result_round_trips_through_json() -> None:
    res = fake_run(_request())
    again = RunResult.from_json(json.loads(json.dumps(res.to_json())))
    assert again == res
    assert again.metrics() == res.metrics()


def test_store_assembles_a_run_from_streamed_records(tmp_path: Path) -> None:
    res = fake_run(_request())
    store = RunStore(tmp_path / "t.sqlite")
    store.begin(res.started)
    for i in range(len(res.trajectory.k)):
        frame = _frame(res, i)
        store.add_truth(frame)
        store.add_truth(frame)  # a duplicate delivery changes nothing
    for rec in reversed(res.trackouts):
        store.add_record(rec)
    store.commit()
    assert store.status(res.run) == "running"
    store.close()
    store = RunStore(tmp_path / "t.sqlite")  # a restart loses nothing
    assert [s.run for s in store.running()] == [res.run]
    ended = RunEnded(run=res.run, k=res.ended.k, t_s=res.ended.t_s, reason=res.ended.reason)
    got = store.end(ended)
    assert got is not None
    assert got.trackouts == res.sorted().trackouts
    assert got.trajectory == res.trajectory
    assert store.status(res.run) == "ended"


def test_trajectory_builder_decimates_but_keeps_the_last_frame() -> None:
    b = TrajectoryBuilder()
    for k in range(101):
        b.add(
            TruthFrame(
                run="r",
                k=k,
                t_s=k / 2,
                robots=[
                    RobotTruth(
                        robot=0,
                        x=k / 100,
                        y=1.0,
                        theta=0.0,
                        conc=0.0,
                        gas=0.0,
                        wind_u=0.0,
                        wind_v=0.0,
                    )
                ],
            )
        )
    t = b.build(max_frames=10)
    assert len(t.k) <= 11
    assert (t.k[0], t.k[-1]) == (0, 100)
    assert t.xy[0][-1] == (1.0, 1.0)


def test_collector_closes_a_run_whose_end_was_missed(tmp_path: Path) -> None:
    res = fake_run(_request())
    col = Collector(RunStore(tmp_path / "c.sqlite"))
    col.on_announce(res.started)
    for k in res.trajectory.k[:10]:
        robots = [
            RobotTruth(
                robot=r,
                x=pts[k][0],
                y=pts[k][1],
                theta=0.0,
                conc=0.0,
                gas=0.0,
                wind_u=0.0,
                wind_v=0.0,
            )
            for r, pts in res.trajectory.xy.items()
        ]
        col.on_truth(TruthFrame(run=res.run, k=k, t_s=k * 0.5, robots=robots))
    for rec in res.trackouts[:2]:
        col.on_event(rec)
    assert col.recover() == [res.run]
    got = col.close_lost(res.run, "missed")
    assert got is not None
    assert (got.ended.reason, got.ended.k, got.ended.detail) == ("error", 9, "missed")
    assert len(got.trackouts) == 2
    assert col.recover() == []
    assert col.answer(TrackerMetrics(res.run))["status"] == "ended"
    assert col.on_end(res.ended) is False  # a late end of a closed run changes nothing


def test_collector_finds_the_runs_lost_with_their_simulator(tmp_path: Path) -> None:
    """A run under way is orphaned when its own simulator does not list it (or is gone); a run
    of another simulator, one listed, or one whose end is in are not."""
    col = Collector(RunStore(tmp_path / "c.sqlite"))
    runs = {}
    for name, sim in (("a", "sim0"), ("b", "sim0"), ("c", "sim1"), ("d", "sim0")):
        res = fake_run(_request().model_copy(update={"run": name}))
        runs[name] = res
        col.on_announce(res.started.model_copy(update={"run": name, "sim": sim}))
    col.on_end(runs["d"].ended.model_copy(update={"run": "d"}))  # ending: its grace runs
    assert col.orphaned("sim0", set()) == ["a", "b"]
    assert col.orphaned("sim0", {"b"}) == ["a"]
    assert col.orphaned("sim1", {"c"}) == []
    got = col.close_lost("a", "world simulator sim0 died mid-run", reason="aborted")
    assert got is not None
    assert (got.ended.reason, got.ended.detail) == ("aborted", "world simulator sim0 died mid-run")
    assert col.orphaned("sim0", set()) == ["b"]


def test_collector_is_complete_once_every_robot_not_dropped_has_finished(tmp_path: Path) -> None:
    res = fake_run(_request())
    col = Collector(RunStore(tmp_path / "c.sqlite"))
    col.on_announce(res.started)
    robots = [s.robot for s in res.started.robots]
    assert len(robots) >= 2
    dropped, rest = robots[0], robots[1:]
    for r in rest[:-1]:
        col.on_finished(RobotFinished(run=res.run, robot=r, k=res.ended.k))
    assert not col.complete(res.run)  # not ended yet
    ended = res.ended.model_copy(update={"dropped": [dropped]})
    assert col.on_end(ended)
    assert not col.complete(res.run)  # the last live robot has not finished
    col.on_finished(RobotFinished(run=res.run, robot=rest[-1], k=res.ended.k))
    assert col.complete(res.run)  # the dropped robot is not waited for
    assert col.finalise(res.run) is not None
    assert not col.complete(res.run)  # closed: nothing left to close


def _wire_frames(res: RunResult) -> list[bytes]:
    """The run's truth frames as a simulator's bytes, with what ``decode`` lets through besides
    our encoder's own form: an int where a float is declared, a field this build does not know
    (a newer v1 sender's), ``collisions`` left out (its default)."""
    out = []
    for i, k in enumerate(res.trajectory.k):
        collisions = [c for kc, c in res.collisions if kc == k]
        if i == 3:
            collisions.append(Collision(a=1, x=0.5, y=0.25))  # a wall
        wire = to_wire(_frame(res, i, collisions))
        if i == 1:
            wire["robots"][0]["x"] = 2  # an int for a float
            wire["robots"][1]["later_field"] = [1, 2]
            wire["later_field"] = "x"
        if i == 2:
            del wire["collisions"]
        out.append(msgpack.packb(wire, use_bin_type=True))
    return out


def _ended(store: RunStore, res: RunResult, frames: list[bytes], as_wire: list[bool]) -> RunResult:
    store.begin(res.started)
    for body, keep in zip(frames, as_wire, strict=True):
        frame = decode(body, expect=(TruthFrame,))  # what the service does on arrival
        store.add_truth(frame, body if keep else None)
        store.add_truth(frame, body if keep else None)  # a duplicate delivery changes nothing
    for rec in res.trackouts:
        store.add_record(rec)
    store.commit()
    got = store.end(res.ended)
    assert got is not None
    return got


def test_frames_kept_as_their_wire_bytes_give_the_result_json_gives(tmp_path: Path) -> None:
    res = fake_run(_request())  # seed 0: it has a collision between robots
    frames = _wire_frames(res)
    as_json = _ended(RunStore(tmp_path / "j.sqlite"), res, frames, [False] * len(frames))
    as_wire = _ended(RunStore(tmp_path / "w.sqlite"), res, frames, [True] * len(frames))
    # The same JSON text: an int read where a float is declared would print as 2, not 2.0.
    assert json.dumps(as_wire.to_json()) == json.dumps(as_json.to_json())
    assert as_wire.trajectory.xy[0][1] == (2.0, res.trajectory.xy[0][1][1])
    assert as_wire.trajectory.xy[1] == res.trajectory.xy[1]
    wall = (res.trajectory.k[3], Collision(a=1, x=0.5, y=0.25))
    assert as_wire.collisions == tuple(sorted([*res.collisions, wall], key=lambda c: c[0]))


def test_a_run_under_way_in_an_old_database_ends_whole(tmp_path: Path) -> None:
    """A database whose frames are JSON (written before frames were kept as bytes) and a
    tracker that goes on with bytes: the run ends as if every frame had been stored one way."""
    res = fake_run(_request())
    frames = _wire_frames(res)
    half = len(frames) // 2
    db = tmp_path / "t.sqlite"
    store = RunStore(db)
    store.begin(res.started)
    for body in frames[:half]:
        store.add_truth(decode(body, expect=(TruthFrame,)))  # JSON, as before
    store.close()
    store = RunStore(db)  # the upgraded tracker, restarted
    for body in frames[half:]:
        store.add_truth(decode(body, expect=(TruthFrame,)), body)
    store.commit()
    stored = sqlite3.connect(db).execute("SELECT frame FROM truth ORDER BY k").fetchall()
    assert [type(b) for (b,) in stored] == [str] * half + [bytes] * (len(frames) - half)
    assert store.last_truth(res.run) == decode(frames[-1], expect=(TruthFrame,))
    for rec in res.trackouts:
        store.add_record(rec)
    got = store.end(res.ended)
    assert got is not None
    every_json = _ended(RunStore(tmp_path / "j.sqlite"), res, frames, [False] * len(frames))
    assert json.dumps(got.to_json()) == json.dumps(every_json.to_json())


def test_the_stored_frame_reader_reads_the_models_own_fields() -> None:
    """``_StoredFrame`` names fields of ``TruthFrame`` and ``RobotTruth`` with their types: a
    field renamed or retyped in the models must be renamed here too."""
    for struct, model in ((_StoredFrame, TruthFrame), (_StoredPoint, RobotTruth)):
        for name, hint in typing.get_type_hints(struct).items():
            info = model.model_fields[name]
            base = info.annotation
            if name == "robots":
                assert base == list[RobotTruth]
            elif name == "collisions":
                assert base == list[Collision]
            else:
                assert base is hint, (model.__name__, name, base, hint)


def test_the_result_json_kept_in_memory_is_the_stored_one(tmp_path: Path) -> None:
    res = fake_run(_request())
    db = tmp_path / "t.sqlite"
    store = RunStore(db)
    got = _ended(store, res, _wire_frames(res), [True] * len(res.trajectory.k))
    kept = store.result_json(res.run)
    again = RunStore(db).result_json(res.run)  # another process: read from the file
    assert kept is not None
    assert again is not None
    assert json.dumps(kept) == json.dumps(again) == json.dumps(got.to_json())
    store.begin(res.started)  # a rerun of that name: its old result is no longer its result
    assert store.result_json(res.run) is None
    assert Collector(store).answer(TrackerRun(res.run)) == {"run": res.run, "status": "running"}


def test_a_path_built_on_arrival_is_the_path_read_back(tmp_path: Path) -> None:
    """The store builds the trajectory of a run it began as the frames come, so that the end
    reads nothing back; a run it did not see whole (begun before a restart, or with frames
    before its announcement) is read back. Each way gives the same result, with the frames out
    of order and delivered twice."""
    res = fake_run(_request())
    frames = _wire_frames(res)
    order = frames[1::2] + frames[::2]  # out of order
    got: dict[str, str] = {}
    for how in ("arrival", "restart", "early"):
        db = tmp_path / f"{how}.sqlite"
        store = RunStore(db)
        early = order[:3] if how == "early" else []
        for body in early:  # frames before the announcement: kept, not in the path
            store.add_truth(decode(body, expect=(TruthFrame,)), body)
        store.begin(res.started)
        for i, body in enumerate(order[len(early) :]):
            if how == "restart" and i == len(order) // 2:
                store.close()
                store = RunStore(db)
            store.add_truth(decode(body, expect=(TruthFrame,)), body)
            store.add_truth(decode(body, expect=(TruthFrame,)), body)  # a duplicate
        for rec in res.trackouts:
            store.add_record(rec)
        path = store._paths.get(res.run)
        # The path built on arrival holds every frame only when the store saw the run whole.
        assert (path is not None and len(path) == len(frames)) == (how == "arrival")
        ended = store.end(res.ended)
        assert ended is not None
        got[how] = json.dumps(ended.to_json())
    assert got["arrival"] == got["restart"] == got["early"]
    every_json = _ended(RunStore(tmp_path / "j.sqlite"), res, frames, [False] * len(frames))
    assert got["arrival"] == json.dumps(every_json.to_json())
