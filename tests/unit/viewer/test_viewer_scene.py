"""The live picture folded from a run's messages: what the page shows equals the tracker's record."""

from __future__ import annotations

import json

from recorded import recorded_run, truth_frames

from protocol.messages import BehaviourEvent, TrackOutRecord
from services.viewer.scene import RunScene, heading_of
from services.world_sim.plume_frame import replay_frames


def _events_in_cycle_order(res):  # type: ignore[no-untyped-def]
    recs: list[BehaviourEvent | TrackOutRecord] = [*res.events, *res.trackouts]
    return sorted(recs, key=lambda r: (r.k if isinstance(r, BehaviourEvent) else r.k_end, r.robot))


def test_counts_trails_and_trackouts_follow_the_run() -> None:
    res = recorded_run()
    scene = RunScene(res.started)
    frames = {f.k: f for f in truth_frames(res)}
    events = _events_in_cycle_order(res)
    updates = []
    for k in sorted(frames):
        updates.append(scene.on_truth(frames[k]))
        due = [e for e in events if (e.k if isinstance(e, BehaviourEvent) else e.k_end) == k]
        updates.extend(scene.on_event(e) for e in due)
    m = res.metrics()
    counts = scene.counts()
    assert (counts["trackouts"], counts["successes"]) == (m.trackouts, m.successes)
    assert counts["sr"] == (m.successes / m.trackouts if m.trackouts else None)
    assert len(scene.trackouts) == len(res.trackouts)
    last = frames[max(frames)]
    for r in last.robots:
        assert (scene.robots[r.robot].x, scene.robots[r.robot].y) == (r.x, r.y)
    # every update and the snapshot are plain JSON
    json.dumps([u for u in updates if u is not None])
    snap = scene.snapshot()
    assert json.loads(json.dumps(snap))["counts"] == counts
    assert snap["arena"]["source"] == [res.started.source.x, res.started.source.y]


def test_a_trackout_opens_at_its_start_and_closes_with_its_outcome_once() -> None:
    res = recorded_run()
    scene = RunScene(res.started)
    rec = res.trackouts[0]
    start = next(e for e in res.events if e.robot == rec.robot and e.new == "track_out")
    up = scene.on_event(start)
    assert up is not None
    assert up["open"]["start"] == [start.x, start.y]
    assert scene.counts()["open"] == 1
    closed = scene.on_event(rec)
    assert closed is not None
    assert closed["trackout"]["outcome"] == rec.outcome
    assert closed["trackout"]["heading_rad"] == heading_of(rec)
    assert scene.counts()["open"] == 0
    assert scene.on_event(rec) is None, "a duplicate delivery counts once"
    assert len(scene.trackouts) == 1


def test_old_frames_do_not_move_the_picture_back() -> None:
    res = recorded_run()
    scene = RunScene(res.started)
    frames = truth_frames(res)
    scene.on_truth(frames[5])
    assert scene.on_truth(frames[2]) is None
    assert scene.k == frames[5].k
    plume = list(replay_frames(res.request, 8, every=4))
    assert scene.on_plume(plume[2]) is not None
    assert scene.on_plume(plume[1]) is None
    assert scene.plume is not None
    assert scene.plume["k"] == 8
