"""Every Zenoh key expression the system uses: one builder and one parser per key.

No other module writes a key string or takes one apart. The layout is ``<root>/v1/...`` with a
configurable root (default ``cpt``) and the protocol version segment, so a breaking change gets a
new segment and two deployments on one network use two roots.

Ids are single chunks (``[A-Za-z0-9_-]``, at most 64 characters), so ``*`` always matches exactly
one id and an id can never smuggle in a ``/`` (dora-rs #2666). Builders take an id or, where a
subscription, queryable or query may cover many, ``*``. Parsers take a concrete key (a sample's,
a token's or a reply's) and return a small frozen record, or raise ProtocolError("foreign_key")
when the key is not of that kind; ``vt_db_pattern`` and ``parse_tracker_query`` read the key
expression of an incoming query, which may hold wildcards.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from protocol.errors import ProtocolError

VERSION_SEGMENT = "v1"
DEFAULT_ROOT = "cpt"
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ROOT = re.compile(r"^[A-Za-z0-9_-]{1,32}(/[A-Za-z0-9_-]{1,32}){0,3}$")
_ANY = "*"

# The chunk after ``vt/<db>/`` names the operation; each has one builder and one parser below.
_VT_WRITE, _VT_OPS, _VT_ACK, _VT_NEAR = "write", "ops", "ack", "near"
_VT_STATS, _VT_DUMP, _VT_SYNC, _VT_DIGEST = "stats", "dump", "sync", "digest"
_VT_BATCH, _VT_ACKS = "batch", "acks"
_TRACKER_TOPICS = ("runs", "run", "metrics", "summary")


def check_id(value: str | int, what: str = "id") -> str:
    """Return ``value`` as a key chunk, or raise ProtocolError saying why it cannot be one."""
    text = str(value)
    if not _ID.match(text):
        raise ProtocolError(
            "bad_id",
            f"{what} {text!r} is not a valid key chunk: use 1 to 64 of A-Z a-z 0-9 _ -",
        )
    return text


def _id_or_any(value: str | int, what: str) -> str:
    return _ANY if value == _ANY else check_id(value, what)


# -- parsed keys ------------------------------------------------------------------------------
@dataclass(frozen=True)
class AliveKey:
    """``alive/<service>/<instance>``: one service instance's liveliness token."""

    service: str
    instance: str


@dataclass(frozen=True)
class RunKey:
    """``run/<run>/start`` and ``run/<run>/abort``."""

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


@dataclass(frozen=True)
class Keys:
    """Key builders and parsers for one deployment root."""

    root: str = DEFAULT_ROOT

    def __post_init__(self) -> None:
        if not _ROOT.match(self.root):
            raise ProtocolError("bad_root", f"key root {self.root!r} must be 1 to 4 plain chunks")

    @property
    def base(self) -> str:
        return f"{self.root}/{VERSION_SEGMENT}"

    # -- membership -------------------------------------------------------------------------
    def alive(self, service: str, instance: str | int) -> str:
        """Liveliness token of one service instance."""
        return f"{self.base}/alive/{check_id(service, 'service')}/{check_id(instance, 'instance')}"

    def alive_all(self, service: str | None = None) -> str:
        return f"{self.base}/alive/{check_id(service, 'service') if service else _ANY}/*"

    def parse_alive(self, key: str) -> AliveKey:
        service, instance = self._match(key, "alive", None, None)
        return AliveKey(service, instance)

    def alive_id(self, key: str, service: str | None = None) -> str:
        """The instance id of a liveliness token (of ``service``, when given)."""
        parsed = self.parse_alive(key)
        if service is not None and parsed.service != service:
            raise ProtocolError("foreign_key", f"key {key!r} is not a {service} token")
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
        return f"{self.base}/run/{self._run(run)}/start"

    def sim_run_start(self, sim: str = _ANY, run: str = _ANY) -> str:
        """The same start, asked of one simulator (run control spreads runs over the live
        simulators with it; ``run_start`` goes to whichever answers)."""
        return f"{self.base}/sim/{_id_or_any(sim, 'sim')}/run/{self._run(run)}/start"

    def parse_run_start(self, key: str) -> RunKey:
        """The run of a ``run_start`` or a ``sim_run_start`` key."""
        if self._after_base(key)[:1] == ["sim"]:
            _sim, run = self._match(key, "sim", None, "run", None, "start")
            return RunKey(run)
        (run,) = self._match(key, "run", None, "start")
        return RunKey(run)

    def run_abort(self, run: str = _ANY) -> str:
        return f"{self.base}/run/{self._run(run)}/abort"

    def parse_run_abort(self, key: str) -> RunKey:
        (run,) = self._match(key, "run", None, "abort")
        return RunKey(run)

    def runs_active(self, sim: str = _ANY) -> str:
        """Queryable of a simulator listing the runs it is running now (late-joining agents)."""
        return f"{self.base}/sim/{_id_or_any(sim, 'sim')}/runs"

    # -- one run's channels -----------------------------------------------------------------
    def run_announce(self, run: str = _ANY) -> str:
        return f"{self.base}/run/{self._run(run)}/announce"

    def run_end(self, run: str = _ANY) -> str:
        return f"{self.base}/run/{self._run(run)}/end"

    def truth(self, run: str = _ANY) -> str:
        return f"{self.base}/run/{self._run(run)}/truth"

    def plume(self, run: str = _ANY) -> str:
        """The decimated plume frames of a run (``PlumeFrame``, for watchers only)."""
        return f"{self.base}/run/{self._run(run)}/plume"

    def obs(self, run: str, robot: int | str) -> str:
        return f"{self.base}/run/{self._run(run)}/robot/{self._robot(robot)}/obs"

    def cmd(self, run: str, robot: int | str) -> str:
        return f"{self.base}/run/{self._run(run)}/robot/{self._robot(robot)}/cmd"

    def parse_cmd(self, key: str) -> RobotKey:
        run, robot = self._match(key, "run", None, "robot", None, "cmd")
        return RobotKey(run, robot)

    def fleet_obs(self, run: str = _ANY) -> str:
        """The batched cycle: every robot's observation of a cycle in one message."""
        return f"{self.base}/run/{self._run(run)}/fleet/obs"

    def host_cmd(self, run: str, host: str) -> str:
        """The batched cycle: one robot-agent process's commands of a cycle (``*``: all)."""
        return f"{self.base}/run/{self._run(run)}/host/{_id_or_any(host, 'host')}/cmd"

    def parse_host_cmd(self, key: str) -> HostKey:
        run, host = self._match(key, "run", None, "host", None, "cmd")
        return HostKey(run, host)

    def event(self, run: str = _ANY, robot: int | str = _ANY) -> str:
        return f"{self.base}/run/{self._run(run)}/robot/{self._robot(robot)}/event"

    # -- VT store ----------------------------------------------------------------------------
    def vt_write(self, db: str = _ANY, replica: str = _ANY) -> str:
        """Write queries (the quorum write path), answered by each replica."""
        return self._vt(db, _VT_WRITE, replica, "replica")

    def parse_vt_write(self, key: str) -> VtReplicaKey:
        return VtReplicaKey(*self._match(key, "vt", None, _VT_WRITE, None))

    def vt_ops(self, db: str = _ANY, actor: str = _ANY) -> str:
        """Published writes of one writer (the pub/sub write path)."""
        return self._vt(db, _VT_OPS, actor, "actor")

    def parse_vt_ops(self, key: str) -> VtActorKey:
        return VtActorKey(*self._match(key, "vt", None, _VT_OPS, None))

    def vt_ack(self, db: str = _ANY, actor: str = _ANY) -> str:
        """Acknowledgements of published writes, addressed to the writer ``actor``."""
        return self._vt(db, _VT_ACK, actor, "actor")

    def parse_vt_ack(self, key: str) -> VtActorKey:
        return VtActorKey(*self._match(key, "vt", None, _VT_ACK, None))

    def vt_batch(self, db: str = _ANY, writer: str = _ANY) -> str:
        """Write batches published by one client process ``writer`` (many writes each)."""
        return self._vt(db, _VT_BATCH, writer, "writer")

    def parse_vt_batch(self, key: str) -> VtActorKey:
        return VtActorKey(*self._match(key, "vt", None, _VT_BATCH, None))

    def vt_acks(self, db: str = _ANY, writer: str = _ANY) -> str:
        """Batched acknowledgements (one per replica and committed group), to ``writer``."""
        return self._vt(db, _VT_ACKS, writer, "writer")

    def parse_vt_acks(self, key: str) -> VtActorKey:
        return VtActorKey(*self._match(key, "vt", None, _VT_ACKS, None))

    def vt_near(self, db: str = _ANY, replica: str = _ANY) -> str:
        """Neighbourhood reads."""
        return self._vt(db, _VT_NEAR, replica, "replica")

    def parse_vt_near(self, key: str) -> VtReplicaKey:
        return VtReplicaKey(*self._match(key, "vt", None, _VT_NEAR, None))

    def vt_stats(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._vt(db, _VT_STATS, replica, "replica")

    def parse_vt_stats(self, key: str) -> VtReplicaKey:
        return VtReplicaKey(*self._match(key, "vt", None, _VT_STATS, None))

    def vt_dump(self, db: str = _ANY, replica: str = _ANY) -> str:
        return self._vt(db, _VT_DUMP, replica, "replica")

    def parse_vt_dump(self, key: str) -> VtReplicaKey:
        return VtReplicaKey(*self._match(key, "vt", None, _VT_DUMP, None))

    def vt_sync(self, db: str = _ANY, replica: str = _ANY) -> str:
        """Anti-entropy pulls of a replica's whole state."""
        return self._vt(db, _VT_SYNC, replica, "replica")

    def parse_vt_sync(self, key: str) -> VtReplicaKey:
        return VtReplicaKey(*self._match(key, "vt", None, _VT_SYNC, None))

    def vt_digest(self, db: str = _ANY, replica: str = _ANY) -> str:
        """Digests a replica publishes so its peers can tell whether they differ."""
        return self._vt(db, _VT_DIGEST, replica, "replica")

    def parse_vt_digest(self, key: str) -> VtReplicaKey:
        return VtReplicaKey(*self._match(key, "vt", None, _VT_DIGEST, None))

    def vt_db_pattern(self, key: str) -> str:
        """The database pattern of a query reaching a ``vt`` queryable: its key expression may be
        ``vt/<db>/...``, ``vt/*/...``, ``vt/**`` or hold ``$*``; a wildcard reads as ``*``
        (fnmatch), a concrete database as itself."""
        chunks = self._after_base(key)
        if chunks[:1] != ["vt"]:
            raise ProtocolError("foreign_key", f"key {key!r} is not a VT store key")
        pattern = chunks[1] if len(chunks) >= 3 else _ANY
        return _ANY if pattern == "**" else pattern.replace("$*", "*")

    # -- tracker -----------------------------------------------------------------------------
    def tracker_queries(self) -> str:
        """The tracker's queryable: every tracker query."""
        return f"{self.base}/tracker/**"

    def tracker_runs(self, prefix: str = "") -> str:
        return self._tracker("runs", check_id(prefix, "run prefix") if prefix else None)

    def tracker_run(self, run: str) -> str:
        return self._tracker("run", check_id(run, "run"))

    def tracker_metrics(self, run: str) -> str:
        return self._tracker("metrics", check_id(run, "run"))

    def tracker_summary(self, prefix: str = "") -> str:
        return self._tracker("summary", check_id(prefix, "run prefix") if prefix else None)

    def parse_tracker_query(self, key: str) -> TrackerQuery:
        """The tracker query a key asks; ProtocolError("bad_query") saying what is asked wrong."""
        chunks = self._after_base(key)
        if chunks[:1] != ["tracker"]:
            raise ProtocolError("bad_query", f"{key} is not a tracker key")
        rest = chunks[1:]
        topics = ", ".join(_TRACKER_TOPICS)
        if not rest:
            raise ProtocolError("bad_query", f"tracker query needs a topic: {topics}")
        topic, args = rest[0], rest[1:]
        if topic not in _TRACKER_TOPICS:
            raise ProtocolError("bad_query", f"unknown tracker topic {topic!r}: {topics}")
        if topic in ("run", "metrics"):
            if len(args) != 1:
                raise ProtocolError("bad_query", f"tracker/{topic}/<run> names exactly one run")
            run = check_id(args[0], "run")
            return TrackerRun(run) if topic == "run" else TrackerMetrics(run)
        if len(args) > 1:
            raise ProtocolError("bad_query", f"tracker/{topic}[/<prefix>] takes one prefix")
        prefix = check_id(args[0], "run prefix") if args else ""
        return TrackerRuns(prefix) if topic == "runs" else TrackerSummary(prefix)

    def tracker_ended(self, run: str = _ANY) -> str:
        """Published by the tracker once a run's record is complete and stored."""
        return f"{self.base}/tracker/ended/{self._run(run)}"

    # -- diagnostics (services.runtime.echo, benchmarks, tests) ----------------------------
    def echo_in(self, instance: str) -> str:
        return self._echo(instance, "in")

    def echo_out(self, instance: str) -> str:
        return self._echo(instance, "out")

    def echo_ping(self, instance: str = _ANY) -> str:
        """``*``: a query every echo instance answers."""
        return self._echo(instance, "ping")

    def diag(self, *rest: str) -> str:
        """A free namespace for benchmarks and tests (``diag/<chunks...>``); no service uses it."""
        return "/".join([f"{self.base}/diag", *_chunks(rest)])

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _run(run: str) -> str:
        return _id_or_any(run, "run")

    @staticmethod
    def _robot(robot: int | str) -> str:
        return _id_or_any(robot, "robot")

    def _vt(self, db: str, op: str, who: str, what: str) -> str:
        return f"{self.base}/vt/{_id_or_any(db, 'database')}/{op}/{_id_or_any(who, what)}"

    def _tracker(self, topic: str, arg: str | None) -> str:
        return f"{self.base}/tracker/{topic}" + (f"/{arg}" if arg else "")

    def _echo(self, instance: str, channel: str) -> str:
        return f"{self.base}/diag/echo/{_id_or_any(instance, 'instance')}/{channel}"

    def _after_base(self, key: str) -> list[str]:
        prefix = self.base + "/"
        if not key.startswith(prefix):
            raise ProtocolError("foreign_key", f"key {key!r} is not under {self.base}")
        return key[len(prefix) :].split("/")

    def _match(self, key: str, *shape: str | None) -> list[str]:
        """The ids of a concrete key of ``shape`` (literal chunks, ``None`` for an id)."""
        chunks = self._after_base(key)
        if len(chunks) != len(shape) or any(
            want is not None and got != want for got, want in zip(chunks, shape, strict=True)
        ):
            layout = "/".join(want or "<id>" for want in shape)
            raise ProtocolError("foreign_key", f"key {key!r} is not {self.base}/{layout}")
        ids = [got for got, want in zip(chunks, shape, strict=True) if want is None]
        for got in ids:
            if not _ID.match(got):
                raise ProtocolError("foreign_key", f"key {key!r}: {got!r} is not an id")
        return ids


def _chunks(parts: tuple[str, ...]) -> list[str]:
    """Validated key chunks: plain ids or the wildcards ``*`` and ``**``; never empty, ``?`` or ``$``."""
    chunks = [chunk for part in parts for chunk in str(part).split("/")]
    return [c if c in ("*", "**") else check_id(c, "key chunk") for c in chunks]


DEFAULT_KEYS = Keys()
