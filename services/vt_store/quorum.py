"""One write's acknowledgement quorum as a pure state machine (no asyncio, no Zenoh, no clock).

The store client (services/vt_store/bus_client.py) feeds it what happened, with the time
``now_s`` and the live replica ids, and executes what it returns::

    q = WriteQuorum(acks=None, writes="pubsub", resend_s=0.5, wait_s=10.0)
    q.start(now_s)                          # -> [Publish] (pubsub) or [Query]
    q.ack(replica, live, now_s)             # an acknowledgement (either path) -> maybe [Done]
    q.refused(code, message)                # a replica's error reply -> maybe [Refused]
    q.timer(live, now_s)                    # the pub/sub wait ran out -> [Query]
    q.query_done(live, now_s)               # every reply of one query is in -> [Done] |
                                            #   [Query] | [WaitReplicas(s)] | [Unavailable]
    q.deadline_s()                          # when ``timer`` is due (None: no timer running)

Rules: the write is done once the replicas asked for have acknowledged it (``acks=None``: every
live replica, at least one; ``acks=n``: any n distinct ones; duplicate acknowledgements count
once). Published writes not acknowledged within ``resend_s`` of the last acknowledgement go on by
query, which also reports refusals. Queries repeat (a write is idempotent) until enough acks or
``wait_s`` after the first query; with no live replica the client waits for one first. An
acknowledgement, refusal or timer after the verdict is a no-op (the network is late); ``start``
twice is the client's own bug and raises ``Misuse`` (services/misuse.py).
"""

from __future__ import annotations

from collections.abc import Set
from dataclasses import dataclass, field
from typing import Literal

from protocol.errors import ErrorCode
from services.misuse import Misuse

# The error codes that mean "try again", not "no".
RETRYABLE: frozenset[ErrorCode] = frozenset({ErrorCode.SHUTDOWN, ErrorCode.INTERNAL})


@dataclass(frozen=True)
class Publish:
    """Publish the write on ``vt/<db>/ops/<actor>``."""


@dataclass(frozen=True)
class Query:
    """Query every replica's ``vt/<db>/write/*`` with the write."""


@dataclass(frozen=True)
class WaitReplicas:
    """No replica is alive: wait (at most ``timeout_s``) for one, then query again."""

    timeout_s: float


@dataclass(frozen=True)
class Done:
    acked: frozenset[str]


@dataclass(frozen=True)
class Refused:
    code: str
    message: str


@dataclass(frozen=True)
class Unavailable:
    acked: frozenset[str]
    live: frozenset[str]


Verdict = Done | Refused | Unavailable  # a write's last word
Action = Publish | Query | WaitReplicas | Verdict


def enough(acks: int | None, acked: Set[str], live: Set[str]) -> bool:
    return bool(live) and live <= acked if acks is None else len(acked) >= acks


@dataclass
class WriteQuorum:
    acks: int | None
    writes: Literal["query", "pubsub"]
    resend_s: float
    wait_s: float
    acked: set[str] = field(default_factory=set)
    phase: Literal["new", "published", "querying", "over"] = "new"
    resend_at_s: float | None = None
    query_deadline_s: float = 0.0

    def start(self, now_s: float) -> list[Action]:
        if self.phase != "new":
            raise Misuse(f"start() of a write quorum already {self.phase}")
        if self.writes == "pubsub":
            self.phase = "published"
            self.resend_at_s = now_s + self.resend_s
            return [Publish()]
        return self._query(now_s)

    def ack(self, replica: str, live: Set[str], now_s: float) -> list[Action]:
        if self.phase == "over":
            return []
        self.acked.add(replica)
        if self.phase == "published":
            if enough(self.acks, self.acked, live):
                return self._over(Done(frozenset(self.acked)))
            self.resend_at_s = now_s + self.resend_s  # the wait starts again after each ack
        return []

    def refused(self, code: str, message: str) -> list[Action]:
        if self.phase == "over" or code in RETRYABLE:
            return []
        return self._over(Refused(code, message))

    def timer(self, live: Set[str], now_s: float) -> list[Action]:
        if self.phase != "published" or self.resend_at_s is None or now_s < self.resend_at_s:
            return []
        if enough(self.acks, self.acked, live):
            return self._over(Done(frozenset(self.acked)))
        return self._query(now_s)  # not acknowledged in time: the query path says why

    def query_done(self, live: Set[str], now_s: float) -> list[Action]:
        if self.phase != "querying":
            return []
        if enough(self.acks, self.acked, live):
            return self._over(Done(frozenset(self.acked)))
        remaining = self.query_deadline_s - now_s
        if remaining <= 0:
            return self._over(Unavailable(frozenset(self.acked), frozenset(live)))
        if not live:
            return [WaitReplicas(remaining)]
        return [Query()]

    def deadline_s(self) -> float | None:
        return self.resend_at_s if self.phase == "published" else None

    def _query(self, now_s: float) -> list[Action]:
        self.phase = "querying"
        self.resend_at_s = None
        self.query_deadline_s = now_s + self.wait_s
        return [Query()]

    def _over(self, action: Action) -> list[Action]:
        self.phase = "over"
        self.resend_at_s = None
        return [action]
