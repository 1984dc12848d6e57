"""``cpt export RUN --rosbag DIR``: a rosbag2 with MCAP storage that rosbags' reader reads back.

The run is recorded in process (the same cores as the services) and stored in a tracker file, so
the command goes the way a user's does (``--db``); the bag is read with rosbags' own reader and
typestore, and one pose is compared with the tracker's record.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from deploy.cli import main
from protocol.messages import RunRequest
from services.experiments import inproc
from services.tracker.records import RunResult
from services.tracker.storage import RunStore


@cache
def recorded() -> RunResult:
    res = inproc.run(RunRequest(run="bag-a", field="S", method="vtf", seed=7, time_limit_s=60.0))
    assert res.trackouts, "the run should have Track-Outs to draw"
    return res


@pytest.fixture
def tracker_file(tmp_path: Path) -> Path:
    path = tmp_path / "tracker.sqlite"
    store = RunStore(path)
    store.put_result(recorded())
    store.commit()
    store.close()
    return path


def test_export_writes_a_bag_rosbags_reads(
    tracker_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = recorded()
    bag = tmp_path / "bag"
    assert main(["export", res.run, "--rosbag", str(bag), "--db", str(tracker_file)]) == 0
    assert str(bag) in capsys.readouterr().out
    assert (bag / "metadata.yaml").exists()
    assert any(p.suffix == ".mcap" for p in bag.iterdir())
    frames = len(res.trajectory.k)
    robots = sorted(res.trajectory.xy)
    store = get_typestore(Stores.ROS2_JAZZY)  # rosbags' own: poses and markers need nothing of ours
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/cpt/robot0/pose"] == "geometry_msgs/msg/PoseStamped"
        assert types["/tf"] == "tf2_msgs/msg/TFMessage"
        assert types["/cpt/markers"] == "visualization_msgs/msg/MarkerArray"
        assert types["/cpt/robot0/behaviour"] == "std_msgs/msg/String"
        for r in robots:
            assert counts[f"/cpt/robot{r}/pose"] == frames
        assert counts["/tf"] == frames
        # arena + each Track-Out + each stored VT + the plume frames
        n_trackouts = len(res.trackouts)
        assert counts["/cpt/markers"] > 1 + n_trackouts
        for r in robots:
            changes = sum(1 for e in res.events if e.robot == r)
            assert counts[f"/cpt/robot{r}/behaviour"] == 1 + changes  # "wait" at 0, then each
        # One pose against the tracker's record: robot 1 at the 10th recorded cycle.
        i = 10
        k = res.trajectory.k[i]
        want = res.trajectory.xy[robots[1]][i]
        conn = [c for c in reader.connections if c.topic == f"/cpt/robot{robots[1]}/pose"]
        _c, t_ns, raw = list(reader.messages(connections=conn))[i]
        msg = store.deserialize_cdr(raw, "geometry_msgs/msg/PoseStamped")
        assert t_ns == round(k * res.started.cycle_s * 1e9)
        assert math.isclose(msg.pose.position.x, want[0], abs_tol=1e-4)
        assert math.isclose(msg.pose.position.y, want[1], abs_tol=1e-4)
        assert msg.header.frame_id == "map"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t_ns


def test_export_refuses_an_existing_directory(tracker_file: Path, tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    assert (
        main(["export", "bag-a", "--rosbag", str(tmp_path / "bag"), "--db", str(tracker_file)]) == 1
    )


def test_export_takes_mcap_or_rosbag_not_both(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["export", "x", "--mcap", str(tmp_path / "a.mcap"), "--rosbag", str(tmp_path / "b")])
