# mypy: disallow-untyped-calls=False
# (zenoh-python's stubs leave drop/undeclare/close unannotated)
"""What the bus hands out: received samples and replies, subscriptions, incoming queries,
liveliness tokens and declared publishers, each a thin wrapper over one Zenoh object.

``services/runtime/bus.py`` (the session and its declarations) creates them; services only use
them. A subscription's samples cross from Zenoh's threads to the loop through a ``Bridge``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Literal

import zenoh

from protocol.base import Message
from protocol.codec import encode
from protocol.messages import ErrorReply
from services.runtime.bridge import Bridge

Payload = bytes | bytearray | memoryview | Message

PriorityName = Literal[
    "real_time",
    "interactive_high",
    "interactive_low",
    "data_high",
    "data",
    "data_low",
    "background",
]


def as_bytes(payload: Payload) -> bytes:
    if isinstance(payload, Message):
        return encode(payload)
    return bytes(payload)


def priority_of(name: PriorityName | None) -> zenoh.Priority | None:
    return None if name is None else getattr(zenoh.Priority, name.upper())


@dataclass(slots=True)  # not frozen: a frozen dataclass costs 3x per construction, per sample
class Sample:
    """One received publication. ``kind`` is ``put`` or ``delete`` (liveliness: join / leave)."""

    key: str
    payload: bytes
    kind: Literal["put", "delete"] = "put"
    attachment: bytes | None = None  # filled only by ``Bus.subscribe(..., attachments=True)``


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply to a query: ``ok`` with the replier's key, or an error (``key`` None)."""

    ok: bool
    key: str | None
    payload: bytes

    @property
    def is_timeout(self) -> bool:
        """Zenoh's own error reply when the query's timeout expired before all repliers finished."""
        return not self.ok and self.payload == b"Timeout"


DELETE_KIND = zenoh.SampleKind.DELETE


def to_sample(s: zenoh.Sample) -> Sample:
    return Sample(
        str(s.key_expr), s.payload.to_bytes(), "delete" if s.kind == DELETE_KIND else "put"
    )


def to_sample_with_attachment(s: zenoh.Sample) -> Sample:
    att = s.attachment
    return Sample(
        str(s.key_expr),
        s.payload.to_bytes(),
        "delete" if s.kind == DELETE_KIND else "put",
        None if att is None else att.to_bytes(),
    )


def to_reply(r: zenoh.Reply) -> Reply:
    ok = r.ok
    if ok is not None:
        return Reply(True, str(ok.key_expr), ok.payload.to_bytes())
    err = r.err
    return Reply(False, None, err.payload.to_bytes() if err is not None else b"")


class Subscription:
    """An async iterator of ``Sample``s over a bounded bridge; made by ``Bus.subscribe``."""

    def __init__(self, bridge: Bridge[Sample], key: str) -> None:
        self._bridge = bridge
        self.key = key

    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> Sample:
        bridge = self._bridge
        if bridge._buf:  # fast path: no second coroutine per sample
            return bridge._take()
        try:
            return await bridge.get()
        except EOFError:
            raise StopAsyncIteration from None

    async def get(self, timeout_s: float | None = None) -> Sample:
        """The next sample; ``TimeoutError`` after ``timeout_s`` saying what was awaited."""
        try:
            async with asyncio.timeout(timeout_s):
                return await self._bridge.get()
        except TimeoutError:
            raise TimeoutError(f"no sample on {self.key} within {timeout_s} s") from None

    def batches(self, limit: int = 1024) -> AsyncIterator[list[Sample]]:
        return self._bridge.batches(limit)

    @property
    def dropped(self) -> int:
        """Samples lost to the drop_oldest policy so far."""
        return self._bridge.dropped

    @property
    def received(self) -> int:
        return self._bridge.received

    def __len__(self) -> int:
        return len(self._bridge)


class IncomingQuery:
    """A query handed to a queryable's handler: reply 0..n times; the runtime finalizes it."""

    def __init__(self, query: zenoh.Query) -> None:
        self._query = query
        self.key = str(query.key_expr)
        self.selector = str(query.selector)
        params = query.parameters
        raw: Any = params if params is not None else ()  # the stub mistypes __iter__
        self.parameters: dict[str, str] = dict(iter(raw))
        self.payload: bytes | None = query.payload.to_bytes() if query.payload is not None else None
        self.replies = 0

    def reply(self, key: str, payload: Payload) -> None:
        """Reply on ``key`` (concrete, intersecting the query's key)."""
        self._query.reply(key, as_bytes(payload))
        self.replies += 1

    def reply_err(self, payload: Payload) -> None:
        self._query.reply_err(as_bytes(payload))
        self.replies += 1

    def _drop(self) -> None:
        self._query.drop()


Handler = Callable[[IncomingQuery], Awaitable[None]]


class Token:
    """A liveliness token: alive while held. Use as a (sync or async) context manager."""

    def __init__(self, token: zenoh.LivelinessToken, key: str) -> None:
        self._token: zenoh.LivelinessToken | None = token
        self.key = key

    def close(self) -> None:
        token, self._token = self._token, None
        if token is not None:
            with contextlib.suppress(Exception):  # the session may already be closed
                token.undeclare()

    def __enter__(self) -> Token:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def __aenter__(self) -> Token:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()


class Publisher:
    """A declared publisher for one hot key (cheaper than ``Bus.publish`` per message)."""

    def __init__(
        self, pub: zenoh.Publisher, key: str, loop: asyncio.AbstractEventLoop | None = None
    ) -> None:
        self._pub = pub
        self.key = key
        self._loop = loop
        self._listeners: list[Any] = []

    async def publish(self, payload: Payload, *, attachment: bytes | None = None) -> None:
        self.put(payload, attachment=attachment)

    def put(self, payload: Payload, *, attachment: bytes | None = None) -> None:
        """``publish`` without the coroutine, for callers already on the loop."""
        if attachment is None:
            self._pub.put(as_bytes(payload))
        else:
            self._pub.put(as_bytes(payload), attachment=attachment)

    def on_matching(self, callback: Callable[[bool], None]) -> None:
        """Call ``callback(matching)`` on the loop whenever subscribers appear or all leave
        (Zenoh's matching status; the listener lives as long as the publisher)."""
        loop = self._loop
        if loop is None:
            raise RuntimeError("this publisher was made without a loop")

        def on_status(status: Any) -> None:  # a Zenoh thread: hand over, nothing else
            with contextlib.suppress(RuntimeError):  # the loop closed at shutdown
                loop.call_soon_threadsafe(callback, bool(status.matching))

        self._listeners.append(self._pub.declare_matching_listener(on_status))

    @property
    def matching(self) -> bool:
        """Whether some subscriber matches this key now (what is sent otherwise goes nowhere)."""
        status: Any = self._pub.matching_status  # the stubs call it a bool; it is a status
        return bool(status.matching)

    def close(self) -> None:
        for listener in self._listeners:
            with contextlib.suppress(Exception):
                listener.undeclare()
        self._listeners.clear()
        with contextlib.suppress(Exception):
            self._pub.undeclare()

    def __enter__(self) -> Publisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def drain(
    handler: Any,
    bridge: Bridge[Sample],
    batch_max: int,
    convert: Callable[[zenoh.Sample], Sample] = to_sample,
) -> None:
    """Thread body: block in recv() without the GIL, then take what else is queued, hand over."""
    to_sample = convert
    while True:
        try:
            first = handler.recv()
        except Exception:  # ZError: the channel closed (undeclared or session closed)
            return
        batch = [to_sample(first)]
        closed = False
        while len(batch) < batch_max:
            try:
                nxt = handler.try_recv()
            except Exception:  # ZError: closed between recv() and here; hand over what came
                closed = True
                break
            if nxt is None:
                break
            batch.append(to_sample(nxt))
        bridge.put_many(batch)
        if closed:
            return


def reply_err(q: zenoh.Query, err: ErrorReply) -> None:
    with contextlib.suppress(Exception):  # the querier may be gone; nothing else to do
        q.reply_err(encode(err))
