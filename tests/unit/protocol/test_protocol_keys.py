"""Key expressions: layout, validation of ids, builders and parsers derived from one table."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import DEFAULT_KEYS, Keys, ProtocolError, check_id
from protocol.keys import (
    ALIVE,
    SHAPES,
    VT_ACK,
    VT_ACKS,
    VT_BATCH,
    VT_DIGEST,
    VT_DUMP,
    VT_NEAR,
    VT_OPS,
    VT_STATS,
    VT_SYNC,
    VT_WRITE,
    AliveKey,
    KeyTableError,
    RobotKey,
    RunKey,
    Shape,
    TrackerMetrics,
    TrackerQuery,
    TrackerRun,
    TrackerRuns,
    TrackerSummary,
    VtActorKey,
    VtReplicaKey,
)

ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
roots = st.sampled_from(["cpt", "lab2", "lab2/exp", "a/b/c/d"]).map(Keys)
k = DEFAULT_KEYS

VT_REPLICA_SHAPES = [VT_WRITE, VT_NEAR, VT_STATS, VT_DUMP, VT_SYNC, VT_DIGEST]
VT_ACTOR_SHAPES = [VT_OPS, VT_ACK, VT_BATCH, VT_ACKS]
VT_REPLICA_KEYS: list[tuple[Callable[[str, str], str], Callable[[str], VtReplicaKey]]] = [
    (lambda db, who, s=s: k.build(s, VtReplicaKey(db, who)), lambda key, s=s: k.parse(s, key))
    for s in VT_REPLICA_SHAPES
]
VT_ACTOR_KEYS: list[tuple[Callable[[str, str], str], Callable[[str], VtActorKey]]] = [
    (lambda db, who, s=s: k.build(s, VtActorKey(db, who)), lambda key, s=s: k.parse(s, key))
    for s in VT_ACTOR_SHAPES
]


def test_layout() -> None:
    k = Keys()
    assert k.base == "cpt/v1"
    assert k.alive("robot_agent", 3) == "cpt/v1/alive/robot_agent/3"
    assert k.alive_all() == "cpt/v1/alive/*/*"
    assert k.alive_all("vt_store") == "cpt/v1/alive/vt_store/*"
    assert k.obs("r1", 2) == "cpt/v1/run/r1/robot/2/obs"
    assert k.cmd("r1", 2) == "cpt/v1/run/r1/robot/2/cmd"
    assert k.event() == "cpt/v1/run/*/robot/*/event"
    assert k.truth("r1") == "cpt/v1/run/r1/truth"
    assert k.plume("r1") == "cpt/v1/run/r1/plume"
    assert k.plume() == "cpt/v1/run/*/plume"
    assert k.run_start("r1") == "cpt/v1/run/r1/start"
    assert k.run_abort() == "cpt/v1/run/*/abort"
    assert k.runs_active() == "cpt/v1/sim/*/runs"
    assert k.vt_write("db1") == "cpt/v1/vt/db1/write/*"
    assert k.vt_ops() == "cpt/v1/vt/*/ops/*"
    assert k.vt_ack("db1", "w3") == "cpt/v1/vt/db1/ack/w3"
    assert k.vt_near("*", "r2") == "cpt/v1/vt/*/near/r2"
    assert k.vt_stats("db1", "r2") == "cpt/v1/vt/db1/stats/r2"
    assert k.vt_dump("db1", "r2") == "cpt/v1/vt/db1/dump/r2"
    assert k.vt_sync("db1", "r2") == "cpt/v1/vt/db1/sync/r2"
    assert k.vt_digest() == "cpt/v1/vt/*/digest/*"
    assert k.tracker_queries() == "cpt/v1/tracker/**"
    assert k.tracker_runs() == "cpt/v1/tracker/runs"
    assert k.tracker_runs("svc") == "cpt/v1/tracker/runs/svc"
    assert k.tracker_run("r1") == "cpt/v1/tracker/run/r1"
    assert k.tracker_metrics("r1") == "cpt/v1/tracker/metrics/r1"
    assert k.tracker_summary() == "cpt/v1/tracker/summary"
    assert k.tracker_ended("r1") == "cpt/v1/tracker/ended/r1"
    assert k.echo_ping("e1") == "cpt/v1/diag/echo/e1/ping"
    assert k.echo_in("e1") == "cpt/v1/diag/echo/e1/in"
    assert k.echo_out("e1") == "cpt/v1/diag/echo/e1/out"
    assert k.echo_ping() == "cpt/v1/diag/echo/*/ping"
    assert k.diag("bench", "x") == "cpt/v1/diag/bench/x"
    assert k == DEFAULT_KEYS


def test_root_is_configurable() -> None:
    assert Keys("lab2/exp").obs("r", 0) == "lab2/exp/v1/run/r/robot/0/obs"
    for bad in ("", "a//b", "/a", "a/", "a*", "a/**", "a?b", "a b"):
        with pytest.raises(ProtocolError, match="bad_root"):
            Keys(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a b", "a?x=1", "$*", "#", "é", "x" * 65])
def test_ids_are_single_plain_chunks(bad: str) -> None:
    with pytest.raises(ProtocolError) as info:
        check_id(bad)
    assert info.value.code == "bad_id"
    with pytest.raises(ProtocolError):
        DEFAULT_KEYS.alive("robot_agent", bad)
    with pytest.raises(ProtocolError):
        DEFAULT_KEYS.tracker_run(bad)
    if bad != "*":  # run, robot, db and replica may be "*" on purpose (subscriptions)
        with pytest.raises(ProtocolError):
            DEFAULT_KEYS.obs(bad, 1)
        for build, _ in [*VT_REPLICA_KEYS, *VT_ACTOR_KEYS]:
            with pytest.raises(ProtocolError):
                build(bad, "r0")
            with pytest.raises(ProtocolError):
                build("db", bad)


@given(roots, ids, ids)
def test_alive_round_trip(keys: Keys, service: str, instance: str) -> None:
    key = keys.alive(service, instance)
    assert keys.parse_alive(key) == AliveKey(service, instance)
    assert keys.alive_id(key) == instance
    assert keys.alive_id(key, service) == instance
    assert keys.alive_ids([key, "junk", keys.alive(service, "2")], service) == [instance, "2"]


@given(roots, ids, st.integers(0, 4095) | ids)
def test_run_and_robot_round_trips(keys: Keys, run: str, robot: int | str) -> None:
    assert keys.parse_run_start(keys.run_start(run)) == RunKey(run)
    assert keys.parse_run_start(keys.sim_run_start("sim1", run)) == RunKey(run)
    assert keys.parse_run_abort(keys.run_abort(run)) == RunKey(run)
    assert keys.parse_cmd(keys.cmd(run, robot)) == RobotKey(run, str(robot))


@given(roots, ids, ids)
def test_vt_round_trips(keys: Keys, db: str, who: str) -> None:
    for name in ("write", "near", "stats", "dump", "sync", "digest"):
        build, shape = getattr(keys, f"vt_{name}"), SHAPES[f"vt_{name}"]  # type: ignore[index]
        assert keys.parse(shape, build(db, who)) == VtReplicaKey(db, who)
        assert keys.vt_db_pattern(build(db, who)) == db
    for name in ("ops", "ack", "batch", "acks"):
        build, shape = getattr(keys, f"vt_{name}"), SHAPES[f"vt_{name}"]  # type: ignore[index]
        assert keys.parse(shape, build(db, who)) == VtActorKey(db, who)
    assert keys.parse_vt_ops(keys.vt_ops(db, who)) == VtActorKey(db, who)
    assert keys.parse_vt_batch(keys.vt_batch(db, who)) == VtActorKey(db, who)


def _record(shape: Shape[object], values: st.DataObject) -> object:
    """A record of ``shape`` with drawn ids (an optional field may be absent)."""
    fields = {}
    for c in shape.chunks:
        if c.literal is None:
            fields[c.field] = values.draw(ids | st.just("") if c.optional else ids, c.field)
    return shape.record(**fields)


@given(roots, st.sampled_from(list(SHAPES.values())), st.data())
def test_every_shape_round_trips(keys: Keys, shape: Shape[object], data: st.DataObject) -> None:
    """build then parse gives the record back, for every shape of the table; the key is under
    the root, and no other shape parses it (the table has no two shapes for one key)."""
    record = _record(shape, data)
    key = keys.build(shape, record)
    assert key.startswith(keys.base + "/")
    assert keys.parse(shape, key) == record
    for other in SHAPES.values():
        if other is not shape:
            with pytest.raises(ProtocolError, match="foreign_key"):
                keys.parse(other, key)


@given(st.sampled_from(list(SHAPES.values())), st.data())
def test_every_wildcard_field_builds_a_pattern(shape: Shape[object], data: st.DataObject) -> None:
    """A ``{field*}`` may be ``*`` (a subscription); a plain ``{field}`` must be an id."""
    record = _record(shape, data)
    for c in shape.chunks:
        if c.literal is None and not c.optional:
            starred = dataclasses.replace(record, **{c.field: "*"})  # type: ignore[type-var]
            if c.wildcard:
                assert "/*" in k.build(shape, starred)
                with pytest.raises(ProtocolError, match="foreign_key"):
                    k.parse(shape, k.build(shape, starred))  # a pattern is not a concrete key
            else:
                with pytest.raises(ProtocolError, match="bad_id"):
                    k.build(shape, starred)
    assert k.build(ALIVE, AliveKey("*", "*"), wildcards=True) == k.alive_all()


def test_a_record_that_does_not_fit_its_layout_is_refused() -> None:
    """mypy cannot see a layout's fields; the table checks them against the record at import."""
    with pytest.raises(KeyTableError, match=r"fills \('db', 'replica'\).*VtActorKey"):
        Shape("vt_write", VtActorKey)
    with pytest.raises(ProtocolError, match="bad_id"):
        k.build(VT_WRITE, VtReplicaKey("db", "a/b"))  # an id never smuggles in a /


def test_the_table_is_what_the_named_builders_write() -> None:
    """The named builders are the table's: the same strings as before the table existed."""
    assert k.sim_run_start("s1", "r1") == "cpt/v1/sim/s1/run/r1/start"
    assert k.fleet_obs("r1") == "cpt/v1/run/r1/fleet/obs"
    assert k.host_cmd("r1", "h0") == "cpt/v1/run/r1/host/h0/cmd"
    assert k.host_cmd("r1", "*") == "cpt/v1/run/r1/host/*/cmd"
    assert k.vt_batch("db1", "w0") == "cpt/v1/vt/db1/batch/w0"
    assert k.vt_acks() == "cpt/v1/vt/*/acks/*"
    assert k.run_announce() == "cpt/v1/run/*/announce"
    assert k.run_end("r1") == "cpt/v1/run/r1/end"
    assert k.tracker_summary("p") == "cpt/v1/tracker/summary/p"
    assert k.tracker_ended() == "cpt/v1/tracker/ended/*"
    assert [s.layout for s in SHAPES.values()][:2] == [
        "alive/{service}/{instance}",
        "run/{run*}/start",
    ]


@given(roots, ids)
def test_tracker_round_trips(keys: Keys, run: str) -> None:
    cases: list[tuple[str, TrackerQuery]] = [
        (keys.tracker_runs(), TrackerRuns()),
        (keys.tracker_runs(run), TrackerRuns(run)),
        (keys.tracker_run(run), TrackerRun(run)),
        (keys.tracker_metrics(run), TrackerMetrics(run)),
        (keys.tracker_summary(), TrackerSummary()),
        (keys.tracker_summary(run), TrackerSummary(run)),
    ]
    for key, query in cases:
        assert keys.parse_tracker_query(key) == query


def test_each_parser_rejects_the_other_keys() -> None:
    """A key of one kind never parses as another: the operation chunk is checked."""
    pairs = [*VT_REPLICA_KEYS, *VT_ACTOR_KEYS]
    for i, (build, _) in enumerate(pairs):
        for j, (_, parse) in enumerate(pairs):
            if i != j:
                with pytest.raises(ProtocolError, match="foreign_key"):
                    parse(build("db", "r0"))  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match="foreign_key"):
        k.parse_run_start(k.run_abort("r1"))
    with pytest.raises(ProtocolError, match="foreign_key"):
        k.parse_cmd(k.obs("r1", 0))


@pytest.mark.parametrize(
    "key",
    [
        "",
        "cpt",
        "cpt/v1",
        "cpt/v2/alive/robot/1",  # another protocol version
        "other/v1/alive/robot/1",  # another root
        "cpt/v1/alive/robot",
        "cpt/v1/alive/robot/1/extra",
        "cpt/v1/alive/robot/",
        "cpt/v1/alive//1",
        "cpt/v1/alive/robot/*",  # a wildcard is not an id
        "cpt/v1/alive/robot/$*",
        "cpt/v1/alive/robot/é",
        "cpt/v1/alive/robot/" + "x" * 65,
        "cpt/v1/run/r1/start",
    ],
)
def test_alive_parser_rejects_malformed_keys(key: str) -> None:
    with pytest.raises(ProtocolError) as info:
        k.parse_alive(key)
    assert info.value.code == "foreign_key"
    assert k.alive_ids([key]) == []


def test_alive_id_checks_the_service() -> None:
    with pytest.raises(ProtocolError, match="foreign_key"):
        k.alive_id(k.alive("world_sim", "s1"), "robot")
    assert k.alive_ids([k.alive("world_sim", "s1"), k.alive("robot", "3")], "robot") == ["3"]


@pytest.mark.parametrize(
    "key",
    [
        "cpt/v1/vt/db/ops",
        "cpt/v1/vt/db/ops/a/b",
        "cpt/v1/vt/*/ops/a",
        "cpt/v1/vt/db/ops/**",
        "cpt/v1/vt/db/OPS/a",
        "cpt/v1/run/db/ops/a",
        "cpt/v1/vt/db/ops/a?x=1",
    ],
)
def test_vt_parsers_reject_malformed_keys(key: str) -> None:
    with pytest.raises(ProtocolError, match="foreign_key"):
        k.parse_vt_ops(key)


@given(st.text(max_size=80))
def test_parsers_never_raise_anything_but_protocol_error(key: str) -> None:
    parsers: list[Callable[[str], object]] = [
        k.parse_alive,
        k.parse_run_start,
        k.parse_cmd,
        k.parse_tracker_query,
        k.vt_db_pattern,
        *(parse for _, parse in [*VT_REPLICA_KEYS, *VT_ACTOR_KEYS]),
    ]
    for parse in parsers:
        with contextlib.suppress(ProtocolError):
            parse(key)


def test_vt_db_pattern_of_query_key_expressions() -> None:
    assert k.vt_db_pattern("cpt/v1/vt/db1/near/r0") == "db1"
    assert k.vt_db_pattern("cpt/v1/vt/*/near/*") == "*"
    assert k.vt_db_pattern("cpt/v1/vt/**") == "*"
    assert k.vt_db_pattern("cpt/v1/vt/**/near/r0") == "*"
    assert k.vt_db_pattern("cpt/v1/vt/run$*/near/r0") == "run*"
    with pytest.raises(ProtocolError, match="foreign_key"):
        k.vt_db_pattern("cpt/v1/run/r1/start")


@pytest.mark.parametrize(
    ("key", "why"),
    [
        ("cpt/v1/run/r1/start", "not a tracker key"),
        ("cpt/v1/tracker", "needs a topic"),
        ("cpt/v1/tracker/nonsense", "unknown tracker topic"),
        ("cpt/v1/tracker/run", "exactly one run"),
        ("cpt/v1/tracker/metrics/a/b", "exactly one run"),
        ("cpt/v1/tracker/runs/a/b", "one prefix"),
        ("cpt/v1/tracker/run/*", "not a valid key chunk"),
    ],
)
def test_tracker_parser_rejects_malformed_queries(key: str, why: str) -> None:
    with pytest.raises(ProtocolError, match=why):
        k.parse_tracker_query(key)


def test_foreign_root() -> None:
    with pytest.raises(ProtocolError, match="foreign_key"):
        Keys("lab2").parse_cmd(DEFAULT_KEYS.cmd("r", 0))
