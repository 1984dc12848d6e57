"""Every Zenoh key expression the system uses: one table of key shapes, from which each key's
builder and parser are derived.

No other module writes a key string or takes one apart. The layout is ``<root>/v1/...`` with a
configurable root (default ``cpt``) and the protocol version segment, so a breaking change gets a
new segment and two deployments on one network use two roots.

A key shape (``Shape``) is a name (``ShapeName``), a layout of literal chunks and typed fields,
and the frozen record its fields fill (``_layout`` is the table). ``Keys.build(shape, record)``
writes a key and ``Keys.parse(shape, key)`` reads one back into the same record type, both from
the layout: mypy checks that a record fits its shape (``Shape[R]``), that a shape exists (a name
outside ``ShapeName`` does not type-check) and that every name has a layout (``_layout`` ends in
``assert_never``). The named builders (``vt_write(db, replica)`` ...) fill the same layouts for
the call sites, one line each, without building the record first (they are on the hot path).

Ids are single chunks (``[A-Za-z0-9_-]``, at most 64 characters), so ``*`` always matches exactly
one id and an id can never smuggle in a ``/`` (dora-rs #2666). A field written ``{name*}`` in a
layout may be ``*`` when building (a subscription, queryable or query covering many); ``{name}``
must be an id; a last field ``{name?}`` may be absent (the empty string). Parsers take a concrete
key (a sample's, a token's or a reply's) and return the shape's record, or raise
ProtocolError(ErrorCode.FOREIGN_KEY) when the key is not of that shape; ``vt_db_pattern`` and
``parse_tracker_query`` read the key expression of an incoming query, which may hold wildcards.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar, assert_never, get_args

from protocol.errors import ErrorCode, ProtocolError

VERSION_SEGMENT = "v1"
DEFAULT_ROOT = "cpt"
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ROOT = re.compile(r"^[A-Za-z0-9_-]{1,32}(/[A-Za-z0-9_-]{1,32}){0,3}$")
_FIELD = re.compile(r"^\{([a-z_]+)([*?]?)\}$")
_ANY = "*"
_TRACKER_TOPICS = ("runs", "run", "metrics", "summary")
# How an error names a field, where its attribute name is not the word (``db``).
_WHAT = {"db": "database", "prefix": "run prefix"}


def check_id(value: str | int, what: str = "id") -> str:
    """Return ``value`` as a key chunk, or raise ProtocolError saying why it cannot be one."""
    text = str(value)
    if not _ID.match(text):
        raise ProtocolError(
            ErrorCode.BAD_ID,
            f"{what} {text!r} is not a valid key chunk: use 1 to 64 of A-Z a-z 0-9 _ -",
        )
    return text


# -- the records keys parse into ----------------------------------------------------------------
@dataclass(frozen=True)
class AliveKey:
    """``alive/<service>/<instance>``: one service instance's liveliness token."""

    service: str
    instance: str


@dataclass(frozen=True)
class RunKey:
    """``run/<run>/...``: a run's start, abort, announcement, end, truth, plume, fleet
    observations; ``tracker/ended/<run>``."""

    run: str


@dataclass(frozen=True)
class SimKey:
    """``sim/<sim>/runs``: one simulator's list of the runs it is running."""

    sim: str


@dataclass(frozen=True)
class SimRunKey:
    """``sim/<sim>/run/<run>/start``: a run's start asked of one simulator."""

    sim: str
    run: str


@dataclass(frozen=True)
class RobotKey:
    """``run/<run>/robot/<robot>/{obs,cmd,event}``."""

    run: str
    robot: str


@dataclass(frozen=True)
class HostKey:
    """``run/<run>/host/<host>/cmd``: one robot-agent process's command batches."""

    run: str
    host: str


@dataclass(frozen=True)
class VtReplicaKey:
    """``vt/<db>/<op>/<replica>`` for write, near, stats, dump, sync and digest."""

    db: str
    replica: str


@dataclass(frozen=True)
class VtActorKey:
    """``vt/<db>/<op>/<actor>`` for ops (published writes) and ack; for batch and acks the
    chunk names a writer (one client process) rather than an actor."""

    db: str
    actor: str


@dataclass(frozen=True)
class EchoKey:
    """``diag/echo/<instance>/{in,out,ping}``: the echo service's channels."""

    instance: str


@dataclass(frozen=True)
class TrackerRuns:
    """``tracker/runs[/<prefix>]``: the runs whose name starts with ``prefix``."""

    prefix: str = ""


@dataclass(frozen=True)
class TrackerRun:
    """``tracker/run/<run>``: one run's record."""

    run: str


@dataclass(frozen=True)
class TrackerMetrics:
    """``tracker/metrics/<run>``: one run's metrics as a cell summary."""

    run: str


@dataclass(frozen=True)
class TrackerSummary:
    """``tracker/summary[/<prefix>]``: the summary of the runs whose name starts with ``prefix``."""

    prefix: str = ""


TrackerQuery = TrackerRuns | TrackerRun | TrackerMetrics | TrackerSummary


# -- the table of key shapes ------------------------------------------------------------------
ShapeName = Literal[
    "alive",
    "run_start",
    "sim_run_start",
    "run_abort",
    "runs_active",
    "runs_brief",
    "run_announce",
    "run_brief",
    "run_end",
    "truth",
    "plume",
    "obs",
    "cmd",
    "fleet_obs",
    "host_cmd",
    "event",
    "vt_write",
    "vt_ops",
    "vt_ack",
    "vt_batch",
    "vt_acks",
    "vt_near",
    "vt_stats",
    "vt_dump",
    "vt_sync",
    "vt_digest",
    "tracker_runs",
    "tracker_run",
    "tracker_metrics",
    "tracker_summary",
    "tracker_ended",
    "echo_in",
    "echo_out",
    "echo_ping",
]


def _layout(name: ShapeName) -> str:
    """Each shape's layout after ``<root>/v1/``: literal chunks and ``{field}`` chunks."""
    match name:
        case "alive":  # a liveliness token: both chunks concrete
            return "alive/{service}/{instance}"
        # run control: queries answered by a world simulator
        case "run_start":
            return "run/{run*}/start"
        case "sim_run_start":  # the same start asked of one simulator (run control spreads runs)
            return "sim/{sim*}/run/{run*}/start"
        case "run_abort":
            return "run/{run*}/abort"
        case "runs_active":  # the runs a simulator runs now, announced (tracker, viewer ask)
            return "sim/{sim*}/runs"
        case "runs_brief":  # the same runs as the robots are told of them (late-joining agents)
            return "sim/{sim*}/briefs"
        # one run's channels
        case "run_announce":  # the simulator's RunStarted, source included
            return "run/{run*}/announce"
        case "run_brief":  # the same without the source: what the robots are told
            return "run/{run*}/brief"
        case "run_end":
            return "run/{run*}/end"
        case "truth":
            return "run/{run*}/truth"
        case "plume":  # decimated plume frames (PlumeFrame, for watchers only)
            return "run/{run*}/plume"
        case "obs":
            return "run/{run*}/robot/{robot*}/obs"
        case "cmd":
            return "run/{run*}/robot/{robot*}/cmd"
        case "fleet_obs":  # the batched cycle: every robot's observation in one message
            return "run/{run*}/fleet/obs"
        case "host_cmd":  # the batched cycle: one robot-agent process's commands
            return "run/{run*}/host/{host*}/cmd"
        case "event":
            return "run/{run*}/robot/{robot*}/event"
        # VT store: the chunk after vt/<db>/ names the operation
        case "vt_write":  # write queries (the quorum write path), answered by each replica
            return "vt/{db*}/write/{replica*}"
        case "vt_ops":  # published writes of one writer (the pub/sub write path)
            return "vt/{db*}/ops/{actor*}"
        case "vt_ack":  # acknowledgements of published writes, to the writer
            return "vt/{db*}/ack/{actor*}"
        case "vt_batch":  # write batches of one client process (many writes each)
            return "vt/{db*}/batch/{actor*}"
        case "vt_acks":  # batched acknowledgements (one per replica and committed group)
            return "vt/{db*}/acks/{actor*}"
        case "vt_near":  # neighbourhood reads
            return "vt/{db*}/near/{replica*}"
        case "vt_stats":
            return "vt/{db*}/stats/{replica*}"
        case "vt_dump":
            return "vt/{db*}/dump/{replica*}"
        case "vt_sync":  # anti-entropy pulls of a replica's whole state
            return "vt/{db*}/sync/{replica*}"
        case "vt_digest":  # digests a replica publishes so its peers can tell they differ
            return "vt/{db*}/digest/{replica*}"
        # tracker queries name one run, or an optional prefix of run names
        case "tracker_runs":
            return "tracker/runs/{prefix?}"
        case "tracker_run":
            return "tracker/run/{run}"
        case "tracker_metrics":
            return "tracker/metrics/{run}"
        case "tracker_summary":
            return "tracker/summary/{prefix?}"
        case "tracker_ended":  # published once a run's record is complete and stored
            return "tracker/ended/{run*}"
        # diagnostics (services.runtime.echo, benchmarks, tests)
        case "echo_in":
            return "diag/echo/{instance*}/in"
        case "echo_out":
            return "diag/echo/{instance*}/out"
        case "echo_ping":  # ``*``: a query every echo instance answers
            return "diag/echo/{instance*}/ping"
        case _:
            assert_never(name)


class KeyTableError(RuntimeError):
    """A shape's layout and its record disagree (a programming error, raised at import)."""


@dataclass(frozen=True)
class _Chunk:
    literal: str | None  # a literal chunk, or None for a field
    field: str = ""
    wildcard: bool = False  # ``{field*}``: a builder may pass ``*``
    optional: bool = False  # ``{field?}``: the last chunk, absent when the field is ""
    what: str = ""  # how an error names the field


R = TypeVar("R")


class Shape(Generic[R]):
    """One key shape: its name, its layout's chunks and the record type its fields fill."""

    __slots__ = (
        "chunks",
        "fields",
        "holes",
        "layout",
        "literals",
        "name",
        "record",
        "short",
        "specs",
        "template",
    )

    def __init__(self, name: ShapeName, record: Callable[..., R]) -> None:
        self.name = name
        self.record = record
        self.layout = _layout(name)
        self.chunks = tuple(_chunk(c, self.layout) for c in self.layout.split("/"))
        self.specs = tuple(c for c in self.chunks if c.literal is None)
        self.fields = tuple(c.field for c in self.specs)
        self.literals = tuple((i, c.literal) for i, c in enumerate(self.chunks) if c.literal)
        self.holes = tuple(i for i, c in enumerate(self.chunks) if c.literal is None)
        # str.format templates of the layout (and of it without an absent optional last field):
        # building a key is on every publication's path, so it is one format call.
        parts = ["{}" if c.literal is None else c.literal for c in self.chunks]
        self.template, self.short = "/".join(parts), "/".join(parts[:-1])
        declared = tuple(f.name for f in dataclasses.fields(record))  # type: ignore[arg-type]
        if declared != self.fields:
            raise KeyTableError(
                f"shape {name}: layout {self.layout} fills {self.fields}, "
                f"but its record {record.__name__} has {declared}"
            )
        if any(c.optional for c in self.chunks[:-1]):
            raise KeyTableError(f"shape {name}: only the last chunk may be optional")

    def __repr__(self) -> str:
        return f"Shape({self.name!r}, {self.layout!r})"


def _chunk(text: str, layout: str) -> _Chunk:
    m = _FIELD.match(text)
    if m is None:
        if not _ID.match(text):
            raise KeyTableError(f"layout {layout}: {text!r} is neither a literal nor a field")
        return _Chunk(text)
    what = _WHAT.get(m[1], m[1])
    return _Chunk(None, m[1], wildcard=m[2] == "*", optional=m[2] == "?", what=what)


ALIVE = Shape("alive", AliveKey)
RUN_START = Shape("run_start", RunKey)
SIM_RUN_START = Shape("sim_run_start", SimRunKey)
RUN_ABORT = Shape("run_abort", RunKey)
RUNS_ACTIVE = Shape("runs_active", SimKey)
RUNS_BRIEF = Shape("runs_brief", SimKey)
RUN_ANNOUNCE = Shape("run_announce", RunKey)
RUN_BRIEF = Shape("run_brief", RunKey)
RUN_END = Shape("run_end", RunKey)
TRUTH = Shape("truth", RunKey)
PLUME = Shape("plume", RunKey)
OBS = Shape("obs", RobotKey)
CMD = Shape("cmd", RobotKey)
FLEET_OBS = Shape("fleet_obs", RunKey)
HOST_CMD = Shape("host_cmd", HostKey)
EVENT = Shape("event", RobotKey)
VT_WRITE = Shape("vt_write", VtReplicaKey)
VT_OPS = Shape("vt_ops", VtActorKey)
VT_ACK = Shape("vt_ack", VtActorKey)
VT_BATCH = Shape("vt_batch", VtActorKey)
VT_ACKS = Shape("vt_acks", VtActorKey)
VT_NEAR = Shape("vt_near", VtReplicaKey)
VT_STATS = Shape("vt_stats", VtReplicaKey)
VT_DUMP = Shape("vt_dump", VtReplicaKey)
VT_SYNC = Shape("vt_sync", VtReplicaKey)
VT_DIGEST = Shape("vt_digest", VtReplicaKey)
TRACKER_RUNS = Shape("tracker_runs", TrackerRuns)
TRACKER_RUN = Shape("tracker_run", TrackerRun)
TRACKER_METRICS = Shape("tracker_metrics", TrackerMetrics)
TRACKER_SUMMARY = Shape("tracker_summary", TrackerSummary)
TRACKER_ENDED = Shape("tracker_ended", RunKey)
ECHO_IN = Shape("echo_in", EchoKey)
ECHO_OUT = Shape("echo_out", EchoKey)
ECHO_PING = Shape("echo_ping", EchoKey)

SHAPES: dict[ShapeName, Shape[Any]] = {
    s.name: s
    for s in (
        *(ALIVE, RUN_START, SIM_RUN_START, RUN_ABORT, RUNS_ACTIVE, RUNS_BRIEF),
        *(RUN_ANNOUNCE, RUN_BRIEF, RUN_END),
        *(TRUTH, PLUME, OBS, CMD, FLEET_OBS, HOST_CMD, EVENT),
        *(VT_WRITE, VT_OPS, VT_ACK, VT_BATCH, VT_ACKS),
        *(VT_NEAR, VT_STATS, VT_DUMP, VT_SYNC, VT_DIGEST),
        *(TRACKER_RUNS, TRACKER_RUN, TRACKER_METRICS, TRACKER_SUMMARY, TRACKER_ENDED),
        *(ECHO_IN, ECHO_OUT, ECHO_PING),
    )
}
"""Every shape by name (the property tests round-trip each)."""
if tuple(SHAPES) != get_args(ShapeName):
    raise KeyTableError(f"SHAPES misses {sorted(set(get_args(ShapeName)) - set(SHAPES))}")
_TRACKER_QUERIES: dict[str, Shape[Any]] = {
    "runs": TRACKER_RUNS,
    "run": TRACKER_RUN,
    "metrics": TRACKER_METRICS,
    "summary": TRACKER_SUMMARY,
}


@dataclass(frozen=True)
class Keys:
    """Key builders and parsers for one deployment root."""

    root: str = DEFAULT_ROOT

    def __post_init__(self) -> None:
        if not _ROOT.match(self.root):
            raise ProtocolError(
                ErrorCode.BAD_ROOT, f"key root {self.root!r} must be 1 to 4 plain chunks"
            )

    @property
    def base(self) -> str:
        return f"{self.root}/{VERSION_SEGMENT}"

    # -- derived from the table ----------------------------------------------------------------
    def build(self, shape: Shape[R], record: R, *, wildcards: bool = False) -> str:
        """The key of ``record`` in ``shape``; ``wildcards``: any field may be ``*`` (a
        subscription to a shape whose fields are otherwise concrete, as ``alive_all``)."""
        values = tuple(getattr(record, f) for f in shape.fields)
        return self._fill(shape, values, wildcards=wildcards)

    def parse(self, shape: Shape[R], key: str) -> R:
        """The record of a concrete key of ``shape``; ProtocolError(ErrorCode.FOREIGN_KEY) if it is not
        one (another shape, root or version, or a chunk that is not an id)."""
        chunks = self._after_base(key)
        n = len(shape.chunks)
        if not (len(chunks) == n or (len(chunks) == n - 1 and shape.chunks[-1].optional)) or any(
            chunks[i] != literal for i, literal in shape.literals
        ):
            raise ProtocolError(
                ErrorCode.FOREIGN_KEY, f"key {key!r} is not {self.base}/{shape.layout}"
            )
        values = [chunks[i] for i in shape.holes if i < len(chunks)]  # an absent optional: ""
        for got in values:
            if not _ID.match(got):
                raise ProtocolError(ErrorCode.FOREIGN_KEY, f"key {key!r}: {got!r} is not an id")
        return shape.record(*values)

    # -- membership -------------------------------------------------------------------------
    def alive(self, service: str, instance: str | int) -> str:
        """Liveliness token of one service instance."""
        return self._fill(ALIVE, (service, str(instance)))

    def alive_all(self, service: str | None = None) -> str:
        return self._fill(ALIVE, (service or _ANY, _ANY), wildcards=True)

    def parse_alive(self, key: str) -> AliveKey:
        return self.parse(ALIVE, key)

    def alive_id(self, key: str, service: str | None = None) -> str:
        """The instance id of a liveliness token (of ``service``, when given)."""
        parsed = self.parse(ALIVE, key)
        if service is not None and parsed.service != service:
            raise ProtocolError(ErrorCode.FOREIGN_KEY, f"key {key!r} is not a {service} token")
        return parsed.instance

    def alive_ids(self, keys: Iterable[str], service: str | None = None) -> list[str]:
        """The instance ids of the well-formed tokens among ``keys`` (of ``service``, if given),
        in order; a token that is not ours is skipped, so a stray one cannot stop a service."""
        out = []
        for key in keys:
            try:
                out.append(self.alive_id(key, service))
            except ProtocolError:
                continue
        return out

    # -- run control (queries answered by a world simulator) ---------------------------------
    def run_start(self, run: str = _ANY) -> str:
        """``*``: the simulator's queryable for every run's start."""
        return self._fill(RUN_START, (run,))

    def sim_run_start(self, sim: str = _ANY, run: str = _ANY) -> str:
        """The same start, asked of one simulator (``run_start`` goes to whichever answers)."""
        return self._fill(SIM_RUN_START, (sim, run))

    def parse_run_start(self, key: str) -> RunKey:
        """The run of a ``run_start`` or a ``sim_run_start`` key."""
        if self._after_base(key)[:1] == ["sim"]:
            return RunKey(self.parse(SIM_RUN_START, key).run)
        return self.parse(RUN_START, key)

    def run_abort(self, run: str = _ANY) -> str:
        return self._fill(RUN_ABORT, (run,))

    def parse_run_abort(self, key: str) -> RunKey:
        return self.parse(RUN_ABORT, key)

    def runs_active(self, sim: str = _ANY) -> str:
        """Queryable of a simulator listing the runs it is running now, as announced (the
        tracker at restart, a viewer that joined late)."""
        return self._fill(RUNS_ACTIVE, (sim,))

    def runs_brief(self, sim: str = _ANY) -> str:
        """The same runs as the robots are told of them (late-joining agents)."""
        return self._fill(RUNS_BRIEF, (sim,))

    # -- one run's channels -----------------------------------------------------------------
    def run_announce(self, run: str = _ANY) -> str:
        return self._fill(RUN_ANNOUNCE, (run,))

    def run_brief(self, run: str = _ANY) -> str:
        return self._fill(RUN_BRIEF, (run,))

    def run_end(self, run: str = _ANY) -> str:
        return self._fill(RUN_END, (run,))

    def truth(self, run: str = _ANY) -> str:
        return self._fill(TRUTH, (run,))

    def plume(self, run: str = _ANY) -> str:
        """The decimated plume frames of a run (``PlumeFrame``, for watchers only)."""
        return self._fill(PLUME, (run,))

    def obs(self, run: str, robot: int | str) -> str:
        return self._fill(OBS, (run, str(robot)))

    def cmd(self, run: str, robot: int | str) -> str:
        return self._fill(CMD, (run, str(robot)))

    def parse_cmd(self, key: str) -> RobotKey:
        return self.parse(CMD, key)

    def fleet_obs(self, run: str = _ANY) -> str:
        """The batched cycle: every robot's observation of a cycle in one message."""
        return self._fill(FLEET_OBS, (run,))

    def host_cmd(self, run: str, host: str) -> str:
        """The batched cycle: one robot-agent process's commands of a cycle (``*``: all)."""
        return self._fill(HOST_CMD, (run, host))

    def parse_host_cmd(self, key: str) -> HostKey:
        return self.parse(HOST_CMD, key)

    def event(self, run: str = _ANY, robot: int | str = _ANY) -> str:
        return self._fill(EVENT, (run, str(robot)))

    # -- VT store ----------------------------------------------------------------------------
    def vt_write(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._fill(VT_WRITE, (db, replica))

    def vt_ops(self, db: str = _ANY, actor: str = _ANY) -> str:
        return self._fill(VT_OPS, (db, actor))

    def parse_vt_ops(self, key: str) -> VtActorKey:
        return self.parse(VT_OPS, key)

    def vt_ack(self, db: str = _ANY, actor: str = _ANY) -> str:
        return self._fill(VT_ACK, (db, actor))

    def vt_batch(self, db: str = _ANY, writer: str = _ANY) -> str:
        return self._fill(VT_BATCH, (db, writer))

    def parse_vt_batch(self, key: str) -> VtActorKey:
        return self.parse(VT_BATCH, key)

    def vt_acks(self, db: str = _ANY, writer: str = _ANY) -> str:
        return self._fill(VT_ACKS, (db, writer))

    def vt_near(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._fill(VT_NEAR, (db, replica))

    def vt_stats(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._fill(VT_STATS, (db, replica))

    def vt_dump(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._fill(VT_DUMP, (db, replica))

    def vt_sync(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._fill(VT_SYNC, (db, replica))

    def vt_digest(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._fill(VT_DIGEST, (db, replica))

    def vt_db_pattern(self, key: str) -> str:
        """The database pattern of a query reaching a ``vt`` queryable: its key expression may be
        ``vt/<db>/...``, ``vt/*/...``, ``vt/**`` or hold ``$*``; a wildcard reads as ``*``
        (fnmatch), a concrete database as itself."""
        chunks = self._after_base(key)
        if chunks[:1] != ["vt"]:
            raise ProtocolError(ErrorCode.FOREIGN_KEY, f"key {key!r} is not a VT store key")
        pattern = chunks[1] if len(chunks) >= 3 else _ANY
        return _ANY if pattern == "**" else pattern.replace("$*", "*")

    # -- tracker -----------------------------------------------------------------------------
    def tracker_queries(self) -> str:
        """The tracker's queryable: every tracker query."""
        return f"{self.base}/tracker/**"

    def tracker_runs(self, prefix: str = "") -> str:
        return self._fill(TRACKER_RUNS, (prefix,))

    def tracker_run(self, run: str) -> str:
        return self._fill(TRACKER_RUN, (run,))

    def tracker_metrics(self, run: str) -> str:
        return self._fill(TRACKER_METRICS, (run,))

    def tracker_summary(self, prefix: str = "") -> str:
        return self._fill(TRACKER_SUMMARY, (prefix,))

    def parse_tracker_query(self, key: str) -> TrackerQuery:
        """The tracker query a key asks; ProtocolError(ErrorCode.BAD_QUERY) saying what is asked wrong.

        A query's key expression is a person's: this says which part is wrong (a topic, the
        number of arguments, an id), then reads the key with its shape."""
        chunks = self._after_base(key)
        if chunks[:1] != ["tracker"]:
            raise ProtocolError(ErrorCode.BAD_QUERY, f"{key} is not a tracker key")
        rest = chunks[1:]
        topics = ", ".join(_TRACKER_TOPICS)
        if not rest:
            raise ProtocolError(ErrorCode.BAD_QUERY, f"tracker query needs a topic: {topics}")
        topic, args = rest[0], rest[1:]
        shape = _TRACKER_QUERIES.get(topic)
        if shape is None:
            raise ProtocolError(ErrorCode.BAD_QUERY, f"unknown tracker topic {topic!r}: {topics}")
        if not shape.chunks[-1].optional and len(args) != 1:
            raise ProtocolError(ErrorCode.BAD_QUERY, f"tracker/{topic}/<run> names exactly one run")
        if len(args) > 1:
            raise ProtocolError(ErrorCode.BAD_QUERY, f"tracker/{topic}[/<prefix>] takes one prefix")
        for arg in args:
            check_id(arg, _WHAT.get(shape.fields[0], shape.fields[0]))
        query: TrackerQuery = self.parse(shape, key)
        return query

    def tracker_ended(self, run: str = _ANY) -> str:
        """Published by the tracker once a run's record is complete and stored."""
        return self._fill(TRACKER_ENDED, (run,))

    # -- diagnostics (services.runtime.echo, benchmarks, tests) ----------------------------
    def echo_in(self, instance: str) -> str:
        return self._fill(ECHO_IN, (instance,))

    def echo_out(self, instance: str) -> str:
        return self._fill(ECHO_OUT, (instance,))

    def echo_ping(self, instance: str = _ANY) -> str:
        """``*``: a query every echo instance answers."""
        return self._fill(ECHO_PING, (instance,))

    def diag(self, *rest: str) -> str:
        """A free namespace for benchmarks and tests (``diag/<chunks...>``); no service uses it."""
        return "/".join([f"{self.base}/diag", *_chunks(rest)])

    # -- helpers -----------------------------------------------------------------------------
    def _fill(self, shape: Shape[Any], values: tuple[str, ...], *, wildcards: bool = False) -> str:
        """``shape``'s layout with ``values`` in its fields, in order (``build`` without the
        record, for the named builders: the same checks and the same key)."""
        for c, value in zip(shape.specs, values, strict=True):
            if c.optional and value == "":
                return f"{self.base}/{shape.short.format(*values[:-1])}"
            if value != _ANY or not (c.wildcard or wildcards):
                check_id(value, c.what)
        return f"{self.base}/{shape.template.format(*values)}"

    def _after_base(self, key: str) -> list[str]:
        prefix = self.base + "/"
        if not key.startswith(prefix):
            raise ProtocolError(ErrorCode.FOREIGN_KEY, f"key {key!r} is not under {self.base}")
        return key[len(prefix) :].split("/")


def _chunks(parts: tuple[str, ...]) -> list[str]:
    """Validated key chunks: plain ids or the wildcards ``*`` and ``**``; never empty, ``?`` or ``$``."""
    chunks = [chunk for part in parts for chunk in str(part).split("/")]
    return [c if c in ("*", "**") else check_id(c, "key chunk") for c in chunks]


DEFAULT_KEYS = Keys()
