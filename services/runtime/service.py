"""The service runner: one process, one bus, one TaskGroup, a liveliness token, a bounded stop.

``run_service`` opens the bus, declares ``<root>/v1/alive/<service>/<id>``, and runs
``main(ctx)`` in a TaskGroup. SIGINT/SIGTERM (or ``main`` returning) stops the group: every task
is cancelled and has ``shutdown_s`` to clean up (code that catches ``CancelledError`` cleans up
and re-raises). The exit code is 0 for a clean stop, 1 if ``main`` raised, 3 if the shutdown
overran its bound (then the process is ended hard so a supervisor never waits forever).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, NoReturn

from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.keys import Keys, check_id
from services.runtime.bus import Bus, Token
from services.runtime.handles import Sample
from services.runtime.lifeline import die_with_parent
from services.runtime.logs import configure_logging
from services.runtime.settings import SessionSettings
from services.runtime.throttle import Throttle

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_SHUTDOWN_OVERRUN = 3

# Extra time beyond shutdown_s for closing the session before the hard exit, s.
_CLOSE_MARGIN_S = 2.0


class _StopRequested(Exception):
    """Raised inside the TaskGroup to end it (signal received or main returned)."""


@dataclass
class ServiceContext:
    """What ``main`` gets: its bus, keys, logger, the group to start tasks in, its identity."""

    service: str
    instance: str
    bus: Bus
    keys: Keys
    log: logging.Logger
    tg: asyncio.TaskGroup
    settings: SessionSettings
    stopping: asyncio.Event = field(default_factory=asyncio.Event)
    bad_messages: int = 0  # payloads that failed to decode, since the start
    throttle: Throttle = field(default_factory=Throttle)  # log lines of refused input
    _token: Token | None = None

    def decoded(self, sample: Sample, kinds: tuple[type, ...]) -> Any | None:
        """The sample's message if it is one of ``kinds``; else None, logged and counted: a bad
        payload never crashes a service nor changes its state."""
        try:
            return decode(sample.payload, expect=kinds)
        except ProtocolError as exc:
            self.bad(sample.key, exc)
            return None

    def bad(self, key: str, exc: ProtocolError) -> None:
        """A payload refused on ``key``: counted, logged once per code per interval."""
        self.bad_messages += 1
        events = self.throttle.admit(("bad message", exc.code), time.monotonic())
        if events is not None:  # one line per code per interval (services/runtime/throttle.py)
            self.log.warning(
                "bad message",
                extra={
                    "key": key,
                    "code": exc.code,
                    "reason": exc.reason,
                    "bad": self.bad_messages,
                    "events": events,
                },
            )

    def ready(self) -> None:
        """Declare this instance's liveliness token (idempotent). ``run_service(ready="auto")``
        calls it before ``main``; a service that must finish setup first uses ``ready="manual"``."""
        if self._token is None:
            self._token = self.bus.token(self.keys.alive(self.service, self.instance))
            self.log.info("alive", extra={"token": self._token.key, "zid": self.bus.zid})

    def _drop_token(self) -> None:
        if self._token is not None:
            self._token.close()
            self._token = None


Main = Callable[[ServiceContext], Awaitable[None]]

# Which event loop a service runs on (docs/runtime.md): asyncio's own unless this says "uvloop"
# (an optional dependency, the bench extra). bench/bus_cuts.py measures both, side by side,
# through it; uvloop did not pay on the shared machine (docs/performance.md section 8).
EVENT_LOOP_ENV = "CPT_EVENT_LOOP"


def event_loop_factory() -> Callable[[], asyncio.AbstractEventLoop] | None:
    """None (asyncio's loop) unless ``CPT_EVENT_LOOP=uvloop`` asks for libuv's."""
    choice = os.environ.get(EVENT_LOOP_ENV, "asyncio")
    if choice == "asyncio":
        return None
    if choice != "uvloop":
        raise ValueError(f"{EVENT_LOOP_ENV}={choice!r}: expected asyncio or uvloop")
    import uvloop  # only when asked for: it is not a dependency of the services

    factory: Callable[[], asyncio.AbstractEventLoop] = uvloop.new_event_loop
    return factory


def run_service(
    service: str,
    instance: str,
    main: Main,
    settings: SessionSettings,
    *,
    shutdown_s: float = 5.0,
    ready: str = "auto",
    log_level: str = "INFO",
) -> int:
    """Run one service process to completion; returns the exit code (pass it to ``sys.exit``)."""
    check_id(service, "service")
    check_id(instance, "instance")
    log = configure_logging(service, instance, log_level)
    die_with_parent()  # a child of `cpt up` stops when its supervisor dies, even by SIGKILL
    try:
        with asyncio.Runner(loop_factory=event_loop_factory()) as runner:
            return runner.run(_run(service, instance, main, settings, shutdown_s, ready, log))
    except KeyboardInterrupt:  # a signal before the handlers were installed
        return EXIT_OK


async def _run(
    service: str,
    instance: str,
    main: Main,
    settings: SessionSettings,
    shutdown_s: float,
    ready: str,
    log: logging.Logger,
) -> int:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals: list[str] = []

    def on_signal(sig: signal.Signals) -> None:
        signals.append(sig.name)
        if len(signals) > 1:
            log.warning("second signal: exiting now", extra={"signal": sig.name})
            os._exit(EXIT_SHUTDOWN_OVERRUN)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal, sig)

    watchdog: threading.Timer | None = None

    def arm_watchdog() -> None:
        # A thread, not the loop: a task stuck in a blocking call cannot stop a Timer.
        nonlocal watchdog
        if watchdog is None:
            watchdog = threading.Timer(
                shutdown_s + _CLOSE_MARGIN_S, _overrun, args=(log, shutdown_s)
            )
            watchdog.daemon = True
            watchdog.start()

    code = EXIT_OK
    log.info(
        "starting",
        extra={
            "mode": settings.mode,
            "connect": list(settings.connect),
            "listen": list(settings.listen),
        },
    )
    try:
        async with Bus(settings) as bus:
            try:
                code = await _group(
                    service,
                    instance,
                    main,
                    settings,
                    bus,
                    stop,
                    shutdown_s,
                    ready,
                    log,
                    arm_watchdog,
                )
            finally:
                arm_watchdog()
    except ConnectionError as exc:
        log.error("cannot join the bus", extra={"reason": str(exc)})
        code = EXIT_FAILED
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    if watchdog is not None:
        watchdog.cancel()
    log.info("stopped", extra={"exit_code": code, "signal": signals[0] if signals else None})
    return code


async def _group(
    service: str,
    instance: str,
    main: Main,
    settings: SessionSettings,
    bus: Bus,
    stop: asyncio.Event,
    shutdown_s: float,
    ready: str,
    log: logging.Logger,
    arm_watchdog: Callable[[], None],
) -> int:
    failed = False
    overrun = False
    deadline = asyncio.timeout(None)
    ctx: ServiceContext | None = None

    async def watch() -> None:
        await stop.wait()
        if ctx is not None:
            ctx.stopping.set()
        deadline.reschedule(asyncio.get_running_loop().time() + shutdown_s)
        arm_watchdog()
        raise _StopRequested

    async def run_main(c: ServiceContext) -> None:
        await main(c)
        log.info("main returned")
        stop.set()

    try:
        async with deadline, asyncio.TaskGroup() as tg:
            ctx = ServiceContext(service, instance, bus, bus.keys, log, tg, settings)
            tg.create_task(watch(), name="stop-watch")
            if ready == "auto":
                ctx.ready()
            tg.create_task(run_main(ctx), name=f"{service}-main")
    except* _StopRequested:
        pass
    except* TimeoutError as eg:
        if deadline.expired():
            log.error("shutdown overran its bound", extra={"shutdown_s": shutdown_s})
            overrun = True
        else:
            failed = True
            for t_exc in eg.exceptions:
                log.error("service failed", exc_info=t_exc)
    except* Exception as eg2:
        failed = True
        for exc in eg2.exceptions:
            log.error("service failed", exc_info=exc)
    finally:
        if ctx is not None:
            ctx._drop_token()
    if overrun:
        return EXIT_SHUTDOWN_OVERRUN
    return EXIT_FAILED if failed else EXIT_OK


def exit_process(code: int) -> NoReturn:
    """End a service's process with ``code`` once ``run_service`` has returned (its ``__main__``).

    By then everything is stopped: ``main``'s clean-ups ran (the tracker's store and the
    replicas' SQLite files are committed and closed), the token is undeclared and the session is
    closed. What Python's own teardown would add (finalising numpy, pydantic and zenoh's
    objects) is 0.15-0.3 s per process, paid by every process of a deployment at every stop, so
    the logs and standard streams are flushed and the process ends at once.
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def _overrun(log: logging.Logger, shutdown_s: float) -> None:
    with contextlib.suppress(Exception):
        log.error("shutdown did not finish; exiting hard", extra={"shutdown_s": shutdown_s})
        sys.stderr.flush()
    os._exit(EXIT_SHUTDOWN_OVERRUN)
