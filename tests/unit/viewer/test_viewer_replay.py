"""Replay bundles and MCAP recordings of a recorded run, checked against the tracker's record."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from recorded import recorded_run

from services.viewer.mcap_export import export
from services.viewer.replay import headings, replay_of, replay_plume


def conforms(value: Any, schema: dict[str, Any], where: str = "$") -> None:
    """A small JSON Schema check (the subset the export's schemas use)."""
    kind = schema.get("type")
    if "enum" in schema:
        assert value in schema["enum"], f"{where}: {value!r} not in {schema['enum']}"
    if kind == "object":
        assert isinstance(value, dict), where
        props = schema.get("properties", {})
        assert set(schema.get("required", [])) <= set(value), f"{where}: missing fields"
        assert set(value) <= set(props), (
            f"{where}: fields {set(value) - set(props)} not in the schema"
        )
        for k, v in value.items():
            conforms(v, props[k], f"{where}.{k}")
    elif kind == "array":
        assert isinstance(value, list), where
        for i, v in enumerate(value):
            conforms(v, schema["items"], f"{where}[{i}]")
    elif kind == "number":
        assert type(value) in (int, float), where
    elif kind == "integer":
        assert type(value) is int, where
        assert value >= schema.get("minimum", value), where
    elif kind == "string":
        assert isinstance(value, str), where
    elif kind == "boolean":
        assert isinstance(value, bool), where


def test_headings_follow_the_motion_and_hold_when_still() -> None:
    th = headings([(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (1.0, 1.0)], first=3.0)
    assert th == [0.0, 0.0, math.pi / 2, math.pi / 2, math.pi / 2]
    assert headings([(2.0, 2.0)], first=3.0) == [3.0]


def test_the_replay_holds_the_whole_record() -> None:
    res = recorded_run()
    record = res.to_json()
    plume = replay_plume(record, every=8)
    bundle = json.loads(json.dumps(replay_of(record, plume)))
    assert bundle["ks"] == list(res.trajectory.k)
    for r, pts in res.trajectory.xy.items():
        assert [(p[0], p[1]) for p in bundle["robots"][str(r)]] == [
            (round(x, 4), round(y, 4)) for x, y in pts
        ]
    assert len(bundle["trackouts"]) == len(res.trackouts)
    m = res.metrics()
    assert (bundle["counts"]["trackouts"], bundle["counts"]["successes"]) == (
        m.trackouts,
        m.successes,
    )
    assert [f["k"] for f in bundle["plume"]] == list(range(0, res.ended.k + 1, 8))
    assert len(bundle["vts"]) == sum(1 for t in res.trackouts if t.stored)


def test_mcap_export_reads_back_with_foxglove_schemas(tmp_path: Path) -> None:
    res = recorded_run()
    path = tmp_path / "run.mcap"
    counts = export(res.to_json(), path, plume_every=8)
    frames = len(res.trajectory.k)
    robots = sorted(res.trajectory.xy)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        schemas = {s.id: s for s in summary.schemas.values()}
        got = {t: summary.statistics.channel_message_counts[c.id] for t, c in topics.items()}
        assert got == counts
        names = {t: schemas[c.schema_id].name for t, c in topics.items()}
        assert names["/robots"] == names["/trackouts"] == names["/arena"] == "foxglove.SceneUpdate"
        assert names["/plume"] == "foxglove.Grid"
        assert names[f"/robot/{robots[0]}/pose"] == "foxglove.PoseInFrame"
        assert all(schemas[c.schema_id].encoding == "jsonschema" for c in topics.values())
        assert counts["/robots"] == frames
        assert counts["/trackouts"] == len(res.trackouts)
        assert counts["/plume"] == counts["/wind"] == res.ended.k // 8 + 1
        assert all(counts[f"/robot/{r}/pose"] == frames for r in robots)
        # a pose, checked against the tracker's record
        i = frames // 2
        want_t_ns = round(res.trajectory.k[i] * res.started.cycle_s * 1e9)
        topic = f"/robot/{robots[-1]}/pose"
        poses = [
            (m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=[topic])
        ]
        log_time, pose = poses[i]
        assert log_time == want_t_ns
        x, y = res.trajectory.xy[robots[-1]][i]
        assert math.isclose(pose["pose"]["position"]["x"], round(x, 4), abs_tol=1e-9)
        assert math.isclose(pose["pose"]["position"]["y"], round(y, 4), abs_tol=1e-9)
        q = pose["pose"]["orientation"]
        assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0)
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)]
        assert times == sorted(times), "messages are written in log-time order"
        # every message conforms to the JSON Schema its channel names
        for schema, _channel, message in reader.iter_messages():
            conforms(json.loads(message.data), json.loads(schema.data))
        grid = json.loads(next(m.data for _, _, m in reader.iter_messages(topics=["/plume"])))
        assert grid["column_count"] * grid["row_stride"] // grid["column_count"] == 35
        assert grid["fields"] == [{"name": "concentration_level", "offset": 0, "type": 1}]
