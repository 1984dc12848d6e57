"""The tracker's records, store and collector on synthetic runs (no world, no bus)."""

from __future__ import annotations

import json
from pathlib import Path

from protocol.keys import TrackerMetrics
from protocol.messages import RobotFinished, RobotTruth, RunEnded, RunRequest, TruthFrame
from services.tracker.collector import Collector
from services.tracker.records import RunResult, TrajectoryBuilder
from services.tracker.storage import RunStore

from .synthetic import fake_run


def _request() -> RunRequest:
    return RunRequest(
        run="t-M-bus-0", field="M", method="bus", seed=0, world={"fan_period_s": 48.0}
    )


def test_run_result_round_trips_through_json() -> None:
    res = fake_run(_request())
    again = RunResult.from_json(json.loads(json.dumps(res.to_json())))
    assert again == res
    assert again.metrics() == res.metrics()


def test_store_assembles_a_run_from_streamed_records(tmp_path: Path) -> None:
    res = fake_run(_request())
    store = RunStore(tmp_path / "t.sqlite")
    store.begin(res.started)
    for k in res.trajectory.k:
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
        frame = TruthFrame(run=res.run, k=k, t_s=k * 0.5, robots=robots)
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
