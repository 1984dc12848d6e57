# mypy: disallow-untyped-calls=False
# (zenoh-python's stubs leave drop/undeclare/close unannotated)
"""The asyncio adapter over one Zenoh session: publish, subscribe, query, queryable, liveliness.

Rules it keeps (notes section 1.3 and 1.7, measured on zenoh-python 1.10.2):
- Zenoh callbacks never call Zenoh and never block the loop; they hand plain ``bytes`` to the loop
  through a ``Bridge`` (subscriptions) or a future (queries).
- A query is answered from a coroutine and the query object is dropped in ``finally``; otherwise
  the asking side waits for its whole timeout (zenoh-python #459).
- Queries use consolidation NONE (the default would collapse same-key replies, zenoh #2465) and a
  ``Callback(indirect=False)`` (no Python thread spawned per query).
- Every declaration is undeclared and the session closed in ``finally`` (zenoh-python #434: an
  unclosed session hangs the interpreter at exit).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
from collections.abc import AsyncIterator, Callable, Iterator, Mapping
from types import TracebackType
from typing import Any, Literal

import zenoh

from protocol.errors import ErrorCode, ProtocolError
from protocol.keys import Keys
from protocol.messages import ErrorReply
from services.runtime.bridge import Bridge, Policy
from services.runtime.handles import (
    Handler,
    IncomingQuery,
    Payload,
    PriorityName,
    Publisher,
    Reply,
    Sample,
    Subscription,
    Token,
    as_bytes,
    drain,
    priority_of,
    reply_err,
    to_reply,
    to_sample,
    to_sample_with_attachment,
)
from services.runtime.membership import Membership, membership
from services.runtime.reachability import open_failure
from services.runtime.settings import SessionSettings

log = logging.getLogger("cpt.runtime.bus")

Target = Literal["all", "best", "all_complete"]
_TARGETS = {
    "all": zenoh.QueryTarget.ALL,
    "best": zenoh.QueryTarget.BEST_MATCHING,
    "all_complete": zenoh.QueryTarget.ALL_COMPLETE,
}
_NO_CONSOLIDATION = zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE)


def zenoh_config(settings: SessionSettings) -> zenoh.Config:
    """The Zenoh config of ``settings`` (base file, then named fields, then ``extra``)."""
    config = (
        zenoh.Config.from_file(settings.config_file) if settings.config_file else zenoh.Config()
    )
    for path, value in settings.zenoh_pairs():
        try:
            config.insert_json5(path, json.dumps(value))
        except Exception as exc:  # zenoh raises ZError with the config path's complaint
            raise ValueError(f"Zenoh config {path} = {value!r} rejected: {exc}") from None
    return config


class Bus:
    """One Zenoh session used from asyncio. ``async with Bus(settings) as bus: ...``."""

    def __init__(self, settings: SessionSettings | None = None) -> None:
        self.settings = settings or SessionSettings()
        self.keys: Keys = self.settings.keys
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    async def __aenter__(self) -> Bus:
        await self.open()
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    async def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        config = zenoh_config(self.settings)
        try:
            # Opening a peer waits up to ~0.5 s for its first connect attempt: off the loop.
            self._session = await asyncio.to_thread(zenoh.open, config)
        except Exception as exc:
            s = self.settings
            secured = bool(s.auth.user or s.tls.connect_certificate)
            raise open_failure(s.mode, s.connect, s.listen, exc, secured) from None

    def close(self) -> None:
        session, self._session = self._session, None
        if session is not None:
            session.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the bus is not open (use 'async with Bus(settings) as bus')")
        return self._session

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    def _running_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            raise RuntimeError("the bus is not open")
        return self._loop

    # -- publish ------------------------------------------------------------------------------
    async def publish(
        self,
        key: str,
        payload: Payload,
        *,
        reliable: bool = True,
        express: bool = False,
        priority: PriorityName | None = None,
    ) -> None:
        """Put ``payload`` (bytes, or a Message encoded by the codec) on ``key``.

        ``reliable`` selects blocking congestion control: under congestion the put waits (and so
        does the loop, briefly) instead of dropping, which is what commands and store operations
        need. ``reliable=False`` drops under congestion (poses). ``express`` skips batching: lower
        latency, far lower throughput (38k vs 300k msg/s measured).
        """
        self.put(key, payload, reliable=reliable, express=express, priority=priority)

    def put(
        self,
        key: str,
        payload: Payload,
        *,
        reliable: bool = True,
        express: bool = False,
        priority: PriorityName | None = None,
    ) -> None:
        """``publish`` without the coroutine, from any thread (a cycle thread's events)."""
        self.session.put(
            key,
            as_bytes(payload),
            congestion_control=zenoh.CongestionControl.BLOCK
            if reliable
            else zenoh.CongestionControl.DROP,
            express=express or None,
            priority=priority_of(priority),
        )

    def publisher(
        self,
        key: str,
        *,
        reliable: bool = True,
        express: bool = False,
        priority: PriorityName | None = None,
        best_effort: bool = False,
    ) -> Publisher:
        """A declared publisher. ``reliable``: blocking congestion control (as ``publish``).
        ``best_effort``: Zenoh's best-effort reliability on the links as well (what rmw_zenoh
        uses for a best-effort ROS 2 QoS; docs/ros2.md)."""
        pub = self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK
            if reliable
            else zenoh.CongestionControl.DROP,
            express=express or None,
            priority=priority_of(priority),
            reliability=zenoh.Reliability.BEST_EFFORT if best_effort else None,
        )
        return Publisher(pub, key, self._loop)

    async def wait_subscribers(self, key: str, *, timeout_s: float) -> None:
        """Wait until some subscriber matches ``key`` (Zenoh does not buffer for subscribers that
        are not declared yet, so a first message sent earlier is lost)."""
        pub = self.session.declare_publisher(key)
        try:
            await self._wait_matching(pub, f"subscriber of {key}", timeout_s)
        finally:
            with contextlib.suppress(Exception):
                pub.undeclare()

    async def wait_queryables(self, key: str, *, timeout_s: float, target: Target = "all") -> None:
        """Wait until some queryable matches ``key`` (a query sent earlier gets no reply)."""
        querier = self.session.declare_querier(key, target=_TARGETS[target])
        try:
            await self._wait_matching(querier, f"queryable of {key}", timeout_s)
        finally:
            with contextlib.suppress(Exception):
                querier.undeclare()

    async def _wait_matching(self, entity: Any, what: str, timeout_s: float) -> None:
        loop = self._running_loop()
        matched = asyncio.Event()

        def on_status(status: Any) -> None:
            if status.matching:
                with contextlib.suppress(RuntimeError):
                    loop.call_soon_threadsafe(matched.set)

        listener = entity.declare_matching_listener(on_status)
        try:
            if entity.matching_status.matching:
                return
            async with asyncio.timeout(timeout_s):
                await matched.wait()
        except TimeoutError:
            raise TimeoutError(f"no {what} appeared within {timeout_s} s") from None
        finally:
            with contextlib.suppress(Exception):
                listener.undeclare()

    # -- subscribe ----------------------------------------------------------------------------
    @contextlib.asynccontextmanager
    async def subscribe(
        self,
        key: str,
        *,
        policy: Policy = "block",
        maxsize: int = 1024,
        attachments: bool = False,
    ) -> AsyncIterator[Subscription]:
        """Subscribe to ``key`` (may contain ``*``/``**``) with a bounded queue and a policy.

        ``block``: samples queue in a Zenoh FIFO channel drained by one thread in batches (one
        GIL hand-over and one loop wake-up per batch, not per sample); a full queue holds
        Zenoh's receive path. ``drop_oldest``: a callback into a deque that drops the oldest.
        ``attachments``: fill ``Sample.attachment`` (off by default: it costs per sample).
        (Zenoh's own thread putting each sample into the queue, no drain thread, was measured
        and dropped: +7 % wall time on the lock-step keys, docs/performance.md section 8.)
        """
        bridge: Bridge[Sample] = Bridge(self._running_loop(), policy=policy, maxsize=maxsize)
        convert = to_sample_with_attachment if attachments else to_sample
        if policy == "drop_oldest":

            def on_sample(s: zenoh.Sample) -> None:
                bridge.put(convert(s))

            sub: Any = self.session.declare_subscriber(key, on_sample)
            drainer = None
        else:
            sub = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(maxsize))
            drainer = threading.Thread(
                target=drain,
                args=(sub.handler, bridge, min(maxsize, 1024), convert),
                daemon=True,
                name=f"sub {key}",
            )
            drainer.start()
        try:
            yield Subscription(bridge, key)
        finally:
            bridge.close()
            with contextlib.suppress(Exception):
                sub.undeclare()  # closes the channel: the drainer's recv() returns at once
            if drainer is not None:
                await asyncio.to_thread(drainer.join, 5.0)

    @contextlib.contextmanager
    def feed(self, key: str, put: Callable[[Sample], None]) -> Iterator[None]:
        """Subscribe to ``key`` with Zenoh's own thread handing each sample to ``put``: for a
        consumer that is a thread, not the loop (``Inbox.put``, services/runtime/inbox.py). No
        drain thread and no loop wake-up on the way. ``put`` may wait (a full inbox); Zenoh's
        receive path then waits with it, as a full ``block`` subscription's channel makes it."""

        def on_sample(s: zenoh.Sample) -> None:
            try:
                put(to_sample(s))
            except Exception:  # a Zenoh thread must not raise; say what was lost
                log.exception("a fed sample was lost", extra={"key": key})

        sub: Any = self.session.declare_subscriber(key, on_sample)
        try:
            yield
        finally:
            with contextlib.suppress(Exception):
                sub.undeclare()

    # -- query --------------------------------------------------------------------------------
    async def query(
        self,
        selector: str,
        *,
        payload: Payload | None = None,
        parameters: Mapping[str, object] | None = None,
        timeout_s: float = 2.0,
        target: Target = "all",
    ) -> list[Reply]:
        """Ask the matching queryables and return all their replies.

        ``target``: ``"all"`` every matching queryable; ``"best"`` the nearest queryable declared
        ``complete`` for the key if there is one, else all (Zenoh's BEST_MATCHING);
        ``"all_complete"`` every complete one.

        Returns when every queryable reached has finished replying, or after ``timeout_s`` (then
        the list ends with Zenoh's ``Timeout`` error reply, ``Reply.is_timeout``). No queryable
        at all gives ``[]`` at once.
        """
        if parameters:
            sep = ";" if "?" in selector else "?"
            selector = selector + sep + ";".join(f"{k}={v}" for k, v in parameters.items())
        loop = self._running_loop()
        fut: asyncio.Future[list[Reply]] = loop.create_future()
        replies: list[Reply] = []

        def on_reply(r: zenoh.Reply) -> None:  # a zenoh network thread: append and return
            replies.append(to_reply(r))

        def settle() -> None:
            if not fut.done():
                fut.set_result(replies)

        def on_done() -> None:
            with contextlib.suppress(RuntimeError):  # loop closed at shutdown
                loop.call_soon_threadsafe(settle)

        self.session.get(  # type: ignore[call-overload]  # the stub lacks Callback
            selector,
            zenoh.handlers.Callback(on_reply, on_done, indirect=False),
            target=_TARGETS[target],
            consolidation=_NO_CONSOLIDATION,
            timeout=timeout_s,
            payload=None if payload is None else as_bytes(payload),
        )
        # Zenoh always finishes a get by its timeout; the margin only guards against a lost
        # drop callback so this await can never hang.
        try:
            async with asyncio.timeout(timeout_s + 5.0):
                return await fut
        except TimeoutError:
            raise TimeoutError(f"query {selector} did not finish within {timeout_s} s") from None

    # -- queryable ----------------------------------------------------------------------------
    @contextlib.asynccontextmanager
    async def queryable(
        self, key: str, handler: Handler, *, complete: bool = False
    ) -> AsyncIterator[None]:
        """Answer queries on ``key`` with ``async handler(query)``, one task per query.

        A handler that raises ``ProtocolError`` answers with an ``ErrorReply`` carrying its code;
        any other exception is logged and answered with ``ErrorReply(code=ErrorCode.INTERNAL)``. Either
        way the service keeps running. The query is finalized in ``finally``.
        """
        loop = self._running_loop()
        tasks: set[asyncio.Task[None]] = set()
        closing = False

        async def run(q: zenoh.Query) -> None:
            incoming: IncomingQuery | None = None
            try:
                incoming = IncomingQuery(q)
                await handler(incoming)
            except ProtocolError as exc:
                log.warning("bad query", extra={"key": key, "code": exc.code, "reason": exc.reason})
                reply_err(q, ErrorReply(code=exc.code, message=exc.reason[:4096]))
            except asyncio.CancelledError:
                reply_err(q, ErrorReply(code=ErrorCode.SHUTDOWN, message="the service is stopping"))
                raise
            except Exception as exc:
                log.exception("query handler failed", extra={"key": key})
                reply_err(q, ErrorReply(code=ErrorCode.INTERNAL, message=repr(exc)[:4096]))
            finally:
                with contextlib.suppress(Exception):
                    q.drop()

        def spawn(q: zenoh.Query) -> None:
            if closing:
                with contextlib.suppress(Exception):
                    q.drop()
                return
            task = loop.create_task(run(q))
            tasks.add(task)
            task.add_done_callback(tasks.discard)

        def on_query(q: zenoh.Query) -> None:  # zenoh's network thread: hand over, nothing else
            try:
                loop.call_soon_threadsafe(spawn, q)
            except RuntimeError:
                with contextlib.suppress(Exception):
                    q.drop()

        # indirect=False: called on Zenoh's own thread, skipping the hop through a Python
        # callback thread (one thread wake-up less per query). Safe because on_query only
        # schedules, and every blocking zenoh call releases the GIL.
        qbl = self.session.declare_queryable(
            key, zenoh.handlers.Callback(on_query, indirect=False), complete=complete
        )
        try:
            yield
        finally:
            closing = True
            with contextlib.suppress(Exception):
                qbl.undeclare()
            for task in list(tasks):
                task.cancel()
            if tasks:
                await asyncio.gather(*tasks, return_exceptions=True)

    # -- liveliness ---------------------------------------------------------------------------
    def token(self, key: str) -> Token:
        """Declare a liveliness token on ``key``: seen as alive until closed or this process dies."""
        return Token(self.session.liveliness().declare_token(key), key)

    async def alive(self, pattern: str, *, timeout_s: float = 2.0) -> set[str]:
        """The keys of the liveliness tokens alive now that match ``pattern`` (one snapshot)."""
        loop = self._running_loop()
        fut: asyncio.Future[set[str]] = loop.create_future()
        found: set[str] = set()

        def on_reply(r: zenoh.Reply) -> None:
            ok = r.ok
            if ok is not None:
                found.add(str(ok.key_expr))

        def settle() -> None:
            if not fut.done():
                fut.set_result(found)

        def on_done() -> None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle)

        self.session.liveliness().get(
            pattern, zenoh.handlers.Callback(on_reply, on_done, indirect=False), timeout=timeout_s
        )
        async with asyncio.timeout(timeout_s + 5.0):
            return await fut

    @contextlib.asynccontextmanager
    async def liveliness_events(
        self, pattern: str, *, history: bool = True
    ) -> AsyncIterator[Subscription]:
        """Raw liveliness changes: ``put`` = a token appeared, ``delete`` = it went away."""
        bridge: Bridge[Sample] = Bridge(self._running_loop(), policy="block", maxsize=65_536)

        def on_sample(s: zenoh.Sample) -> None:
            bridge.put(to_sample(s))

        sub = self.session.liveliness().declare_subscriber(pattern, on_sample, history=history)
        try:
            yield Subscription(bridge, pattern)
        finally:
            bridge.close()
            with contextlib.suppress(Exception):
                sub.undeclare()

    def membership(
        self, pattern: str | None = None
    ) -> contextlib.AbstractAsyncContextManager[Membership]:
        """A live view of who is alive under ``pattern`` (default: every service of this root)."""
        return membership(self, pattern or self.keys.alive_all())


__all__ = [
    "Bus",
    "Handler",
    "IncomingQuery",
    "Payload",
    "Publisher",
    "Reply",
    "Sample",
    "Subscription",
    "Token",
    "zenoh_config",
]
