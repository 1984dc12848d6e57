"""The one error the wire contract raises, and the codes every refusal is counted by.

Every way a payload can be bad ends in ``ProtocolError``; every code a service puts in a
``ProtocolError``, an ``ErrorReply`` or the barrier's ``Reject`` is an ``ErrorCode`` member, so a
misspelt code is a mypy error, not a counter nobody reads. A ``StrEnum`` member *is* its string:
msgpack packs it and pydantic validates it as that string, so the bytes on the wire are the same
as before the enum (tests/golden). ``ErrorReply.code`` stays a string when decoded: a receiver
keeps taking a code a newer v1 sender adds (docs/contracts.md, message evolution).
"""

from __future__ import annotations

import enum


class ErrorCode(enum.StrEnum):
    """The stable short tags of refusals (docs/contracts.md); the value is what goes on the wire."""

    # the codec and the keys (protocol/)
    BAD_BYTES = "bad_bytes"  # not one msgpack map within the size and depth limits
    BAD_SHAPE = "bad_shape"  # msgpack, but not a map
    BAD_VERSION = "bad_version"  # ``v`` is not this build's protocol version
    UNKNOWN_KIND = "unknown_kind"  # ``kind`` names no registered message (or not one asked for)
    INVALID = "invalid"  # a known kind whose fields fail validation
    OVERSIZE = "oversize"  # over protocol.codec.MAX_PAYLOAD_BYTES
    BAD_ID = "bad_id"  # an id that is not one plain key chunk
    BAD_ROOT = "bad_root"  # a deployment's key root that is not 1 to 4 plain chunks
    FOREIGN_KEY = "foreign_key"  # a key that is not of the kind its parser reads
    BAD_QUERY = "bad_query"  # a tracker query that asks for nothing it serves
    BAD_ARGS = "bad_args"  # a query's arguments that do not parse
    # any queryable (services/runtime/bus.py)
    INTERNAL = "internal"  # the service failed answering: try again
    SHUTDOWN = "shutdown"  # the service is stopping: try another one
    # the world simulator and its barrier (services/world_sim/)
    BAD_REQUEST = "bad_request"
    BAD_PARAMS = "bad_params"  # a method or parameter name nobody knows (lists the valid ones)
    RUN_EXISTS = "run_exists"
    BUSY = "busy"
    UNKNOWN_RUN = "unknown_run"
    WRONG_CHANNEL = "wrong_channel"  # a command or batch on another run's or robot's key
    NOT_IN_RUN = "not_in_run"  # a command of a robot that is not live in the run
    WRONG_CYCLE = "wrong_cycle"  # a command more than one cycle ahead
    FOREIGN_ROBOT = "foreign_robot"  # a host's batch with a command of another host's robot
    # the VT store (services/vt_store/)
    BAD_DB = "bad_db"  # a write naming another database than its key, or a wildcard
    CAPACITY_MISMATCH = "capacity_mismatch"  # a write asking for another N than the database has
    UNKNOWN_DB = "unknown_db"  # a concrete database the replica does not hold
    BAD_PARAMETERS = "bad_parameters"  # a near query without x, y, r
    UNREADABLE = "unreadable"  # an error reply that did not decode (the client's own tag)
    # the store's admission bounds (services/vt_store/admission.py)
    OUT_OF_WINDOW = "out_of_window"  # a cycle or order outside the database's window
    STALE = "stale"  # an insert the window would drop at once
    TOO_MANY_ORPHANS = "too_many_orphans"
    TOO_MANY_DATABASES = "too_many_databases"
    # the robot agent (services/robot_agent/)
    STORE_UNAVAILABLE = "store_unavailable"
    AGENT_ERROR = "agent_error"
    # the echo service's self-test (services/runtime/echo.py)
    ASKED_TO_FAIL = "asked_to_fail"


class ProtocolError(ValueError):
    """A payload or key that does not satisfy the wire contract.

    ``reason`` is a sentence a person can act on; ``code`` is a short stable tag for counting.
    """

    def __init__(self, code: ErrorCode, reason: str) -> None:
        super().__init__(f"{code}: {reason}")
        self.code = code
        self.reason = reason

    def __reduce__(self) -> tuple[type[ProtocolError], tuple[ErrorCode, str]]:
        # A run in a worker process that raises this must reach the parent as itself; the
        # default pickling calls __init__ with the one formatted message and fails there.
        return (type(self), (self.code, self.reason))
