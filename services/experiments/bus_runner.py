"""Run control over the bus (``--transport zenoh``): start a run, wait for its end, fetch its record.

For one ``RunRequest``:
1. subscribe to the tracker's notice ``tracker/ended/<run>``;
2. query ``run/<run>/start`` with the request (one simulator answers ``RunAccepted``, or an
   ``ErrorReply`` that is raised as ``RunControlError`` with its reason);
3. wait for the notice (bounded: the run's time limit plus a margin, wall time);
4. query ``tracker/run/<run>`` for the whole ``RunResult`` the tracker assembled.
If the wait is interrupted or times out, the run is aborted (``run/<run>/abort``). A run that ends
``aborted`` without our asking (the tracker closes the runs of a simulator that died mid-run)
raises ``RunControlError`` with its reason.

The session and its event loop live in a background thread, so ``run_one`` is a plain blocking
callable that several worker threads may call at once (``--workers N`` runs N runs at once, each
under its own id).

``bus_transport`` decides a command's deployment once (``--security``, ``--connect``, the local
default, else an embedded one) and the command keeps it to its end: a deployment that appears on
the local default's port later never changes which one a running command uses (docs/experiments.md).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import functools
import hashlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Coroutine, Iterator, Sequence
from concurrent.futures import Future, wait
from pathlib import Path
from typing import Any

from protocol.codec import decode, unpack
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import AbortRun, ErrorReply, RunAccepted, RunRequest
from services.experiments.campaign import RunControlError
from services.experiments.placement import Placement
from services.runtime import DEFAULT_ROUTER_ENDPOINT, Bus, SessionSettings, Subscription
from services.runtime.reachability import SessionRefused
from services.tracker.records import RunResult

START_TIMEOUT_S = 15.0
START_ATTEMPTS = 4  # asks of run/<run>/start while nobody answers (1 + 2 + 3 s apart)
START_RETRY_S = 1.0
POLL_S = 10.0  # without the tracker's notice, ask its record this often
QUERY_TIMEOUT_S = 10.0
END_MARGIN_S = 120.0  # wall time allowed beyond the run's own time limit (lock-step runs faster)
REQUIRED = ("world_sim", "tracker", "robot_agent")
EMBEDDED_READY_S = 120.0  # the whole deployment alive (world spin-up is per run, not here)
# Where a command without --connect looks for a running local deployment. The variable exists so
# that tests can stand a free port in for 7447, which other users' deployments may hold.
LOCAL_ROUTER_ENV = "CPT_LOCAL_ROUTER"


def local_endpoint() -> str:
    """The local default deployment's router: ``$CPT_LOCAL_ROUTER``, else tcp/127.0.0.1:7447."""
    return os.environ.get(LOCAL_ROUTER_ENV) or DEFAULT_ROUTER_ENDPOINT


class BusRunner:
    """One bus session on a private event loop thread; ``run_one`` is thread-safe and blocking."""

    def __init__(self, settings: SessionSettings) -> None:
        self.settings = settings
        self.keys = settings.keys
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="bus-runner", daemon=True
        )
        self._bus: Bus | None = None
        self._lock = threading.Lock()
        self._runs: set[Future[RunResult]] = set()
        self._placement = Placement()  # used on the runner's own loop only

    def __enter__(self) -> BusRunner:
        self._thread.start()
        self._call(self._open())
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            self._call(self._close())
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10.0)
        self._loop.close()

    def _call(self, coro: Any) -> Any:
        fut: Future[Any] = asyncio.run_coroutine_threadsafe(coro, self._loop)
        return fut.result()

    async def _open(self) -> None:
        self._bus = Bus(self.settings)
        await self._bus.open()

    async def _close(self) -> None:
        if self._bus is not None:
            self._bus.close()

    @property
    def bus(self) -> Bus:
        assert self._bus is not None, "BusRunner used outside its with block"
        return self._bus

    def wait_routes(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Until the simulator's and the tracker's queryables have reached this session (a token
        can be seen before the router has propagated a queryable declared at the same time)."""
        self._call(self._wait_routes(timeout_s))

    async def _wait_routes(self, timeout_s: float) -> None:
        await self.bus.wait_queryables(self.keys.run_start("probe"), timeout_s=timeout_s)
        await self.bus.wait_queryables(self.keys.tracker_runs(), timeout_s=timeout_s)

    def missing_services(self) -> list[str]:
        return list(self._call(self._missing()))

    async def _missing(self) -> list[str]:
        alive = {s: bool(await self.bus.alive(self.keys.alive_all(s))) for s in REQUIRED}
        return [s for s, up in alive.items() if not up]

    def run_one(self, request: RunRequest, sim: str | None = None) -> RunResult:
        """One run, on simulator ``sim`` if named (a lab bridge whose robots the run needs),
        else on the least busy live simulator."""
        return self._take(self._submit(self._run(request, sim)))

    def run_sequence(self, requests: list[RunRequest]) -> list[RunResult]:
        """The runs of one fleet-memory sequence (design §6.2), in order, one after the other.

        Replicas persist their databases, so the sequence's memory gets a name fresh to this
        execution (a rerun must not start from the trails of an earlier one); every run of the
        sequence names that same database, which the replicated store keeps between the runs.
        The results carry the planned requests, so they compare equal to in-process ones.
        """
        token = f"{time.time_ns()}-{threading.get_ident()}"
        out = []
        for req in requests:
            assert req.memory is not None, "a sequence's runs name their memory"
            digest = hashlib.sha256(f"{req.memory}/{token}".encode()).hexdigest()[:20]
            fresh = req.model_copy(update={"memory": f"mem-{digest}"})
            out.append(dataclasses.replace(self.run_one(fresh), request=req))
        return out

    def cancel_all(self, timeout_s: float = 5.0) -> None:
        """Interrupted (Ctrl-C): cancel the runs under way, which aborts each one on the bus."""
        with self._lock:
            runs = list(self._runs)
        for fut in runs:
            fut.cancel()
        wait(runs, timeout=timeout_s)

    def run_stream(self, requests: Sequence[RunRequest]) -> Iterator[RunResult]:
        """The runs one after the other, their results in order, each run started as soon as
        the world has ended the one before: its record is assembled by the tracker and fetched
        while the next run spins up. Still one run at a time on the simulators (what one
        worker means); it only leaves out the run boundary's wait for the record, about 40 ms
        a run (docs/performance.md, section 8.6). A failed run cancels the one started after
        it (which aborts it on the bus) and raises."""
        inflight: collections.deque[Future[RunResult]] = collections.deque()
        try:
            for req in requests:
                released = threading.Event()  # its world ended, or it is over
                fut = self._submit(self._run(req, released=released))
                fut.add_done_callback(functools.partial(_set, released))
                inflight.append(fut)
                released.wait()
                while inflight and inflight[0].done():
                    yield self._take(inflight.popleft())
            while inflight:
                yield self._take(inflight.popleft())
        finally:
            for fut in inflight:
                fut.cancel()
            wait(inflight, timeout=10.0)
            with self._lock:
                self._runs.difference_update(inflight)

    def _submit(self, run: Coroutine[Any, Any, RunResult]) -> Future[RunResult]:
        """``run`` on the runner's loop, known to ``cancel_all`` until ``_take`` has it."""
        fut = asyncio.run_coroutine_threadsafe(run, self._loop)
        with self._lock:
            self._runs.add(fut)
        return fut

    def _take(self, fut: Future[RunResult]) -> RunResult:
        """The run's result (or its error), waited for; ``cancel_all`` forgets it."""
        try:
            return fut.result()
        finally:
            with self._lock:
                self._runs.discard(fut)

    async def _run(
        self, req: RunRequest, named: str | None = None, released: threading.Event | None = None
    ) -> RunResult:
        """One run; ``released``, if given, is set once the world has ended it (its
        ``RunEnded``), before the tracker's record is complete."""
        bus, keys = self.bus, self.keys
        t0 = time.perf_counter()
        if named is None:
            sims = keys.alive_ids(await bus.alive(keys.alive_all("world_sim")), "world_sim")
        else:
            sims = [named]
        sim: str | None = self._placement.take(sims)

        def release() -> None:  # once: the simulator takes the next run of this runner
            nonlocal sim
            self._placement.release(sim)
            sim = None

        def world_ended() -> None:
            release()
            if released is not None:  # not on any other way out: the caller sees the error
                released.set()

        try:
            async with (
                bus.subscribe(keys.tracker_ended(req.run), maxsize=4) as ended,
                bus.subscribe(keys.run_end(req.run), maxsize=4) as world_end,
            ):
                watch = asyncio.create_task(_first(world_end, world_ended))
                await self._start(req, sim)
                try:
                    await self._until_ended(req, ended)
                except BaseException as exc:
                    await self._abort(req.run, f"run control gave up: {type(exc).__name__}")
                    if isinstance(exc, TimeoutError):
                        raise RunControlError(
                            f"run {req.run} did not end within "
                            f"{req.time_limit_s + END_MARGIN_S:.0f} s wall time (aborted); are "
                            "the robot agents and the tracker running?"
                        ) from None
                    raise
                finally:
                    watch.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await watch
        finally:
            release()
        data = await self._ask(self.keys.tracker_run(req.run))
        if data.get("status") != "ended" or "result" not in data:
            raise RunControlError(f"tracker has no result for run {req.run}: {data}")
        result = RunResult.from_json(data["result"])
        if result.ended.reason == "aborted":
            # Nobody here asked for it (our own aborts raise above): e.g. its world simulator
            # died mid-run and the tracker closed it. Not a result a campaign may count.
            raise RunControlError(
                f"run {req.run} aborted at {result.ended.t_s:.1f} s (cycle {result.ended.k}): "
                f"{result.ended.detail or 'no reason given'}"
            )
        return dataclasses.replace(result, wall_s=time.perf_counter() - t0, transport="zenoh")

    async def _until_ended(self, req: RunRequest, ended: Subscription) -> None:
        """The tracker's notice, or (every ``POLL_S`` without it) the tracker's record saying
        the run has ended: a notice published while this session was reconnecting (its router
        restarted) is missed, and the run must not then wait for the whole margin.
        ``TimeoutError`` after the run's limit plus ``END_MARGIN_S``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + req.time_limit_s + END_MARGIN_S
        while True:
            left = deadline - loop.time()
            if left <= 0:
                raise TimeoutError
            try:
                await ended.get(timeout_s=min(POLL_S, left))
                return
            except TimeoutError:
                with contextlib.suppress(RunControlError, TimeoutError, ProtocolError):
                    data = await self._ask(self.keys.tracker_run(req.run))
                    if data.get("status") == "ended":
                        return

    async def _start(self, req: RunRequest, sim: str | None) -> None:
        """Ask simulator ``sim`` (None: whichever answers) to start the run. No answer at all
        (a router restarting: the query or its reply lost) is asked again a few times, of the
        same simulator; a ``run_exists`` refusal of a repeated ask means the first one got
        through, so the run is under way and is followed."""
        key = self.keys.run_start(req.run) if sim is None else self.keys.sim_run_start(sim, req.run)
        for attempt in range(START_ATTEMPTS):
            replies = await self.bus.query(
                key, payload=req, timeout_s=START_TIMEOUT_S, target="best"
            )
            if replies:
                break
            await asyncio.sleep(START_RETRY_S * (attempt + 1))  # backoff while routes come back
        else:
            raise RunControlError(
                f"no world simulator answers {key}; start the services "
                "(`cpt up`) or use --transport inproc"
            )
        reply = replies[0]
        try:
            msg = decode(reply.payload, expect=(RunAccepted, ErrorReply))
        except ProtocolError as exc:
            raise RunControlError(f"run {req.run}: bad reply to start: {exc.reason}") from None
        if isinstance(msg, ErrorReply):
            if msg.code == ErrorCode.RUN_EXISTS and attempt > 0:
                return  # our earlier ask started it; only its answer was lost
            raise RunControlError(f"run {req.run} refused: {msg.code}: {msg.message}")

    async def _abort(self, run: str, reason: str) -> None:
        with contextlib.suppress(Exception):
            await asyncio.shield(
                self.bus.query(
                    self.keys.run_abort(run),
                    payload=AbortRun(run=run, reason=reason),
                    timeout_s=2.0,
                )
            )

    async def _ask(self, key: str) -> dict[str, Any]:
        replies = await self.bus.query(key, timeout_s=QUERY_TIMEOUT_S)
        ok = [r for r in replies if r.ok]
        if not ok:
            raise RunControlError(f"no tracker answered {key}")
        data: dict[str, Any] = unpack(ok[0].payload)
        return data


def _set(event: threading.Event, _: object) -> None:
    event.set()


async def _first(sub: Subscription, then: Callable[[], None]) -> None:
    """``then()`` once ``sub`` has delivered its first sample."""
    with contextlib.suppress(EOFError):
        await sub.get()
        then()


@contextlib.contextmanager
def embedded_deployment(root: str, log_dir: Path, deployment: Path | None = None) -> Iterator[str]:
    """``cpt up`` as a child process on a free loopback port; yields its router endpoint.

    A private port, so a command never collides with a deployment someone else runs on 7447.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    log_dir.mkdir(parents=True, exist_ok=True)
    # No viewer: nobody knows a private deployment's page, and 7480 may be someone else's.
    cmd = [
        sys.executable,
        "-m",
        "deploy",
        "up",
        "--router",
        endpoint,
        "--root",
        root,
        "--log-dir",
        str(log_dir),
        "--id",
        f"embedded-{os.getpid()}",
        "--viewer-http",
        "off",
    ]
    if deployment is not None:
        cmd += ["--deployment", str(deployment)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            if line.startswith("ready:"):
                ready.set()
        ready.set()  # ended: wake the waiter, which checks the exit code

    reader = threading.Thread(target=read, daemon=True, name="embedded-deploy")
    reader.start()
    try:
        if not ready.wait(EMBEDDED_READY_S) or proc.poll() is not None:
            tail = "\n".join(lines[-15:])
            raise RunControlError(
                f"the embedded deployment did not come up ({' '.join(cmd)}):\n{tail}"
            )
        yield endpoint
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        # The reader sees end-of-file once the deployment has exited; then close our pipe end.
        reader.join(timeout=5.0)
        if proc.stdout is not None:
            proc.stdout.close()


def _settings(root: str, endpoint: str) -> SessionSettings:
    return SessionSettings(mode="client", connect=(endpoint,), listen=(), root=root)


@contextlib.contextmanager
def bus_transport(
    root: str = "cpt", connect: str | None = None, settings: SessionSettings | None = None
) -> Iterator[BusRunner]:
    """A ``BusRunner`` (``run_one``, ``cancel_all``) over the bus at ``connect``; without it, over
    the local deployment (``local_endpoint()``, 7447) if one is running there with every service,
    else over an embedded deployment started for this command (and stopped after it). A router
    there that refuses the session (a secured deployment) is an error: nothing is embedded beside
    it. ``settings`` (a secured deployment's, ``--security``): that session exactly, never an
    embedded deployment.

    The choice is made here, once: a command opens this once and runs everything through it, so
    the local default is probed once per command, before its first run."""
    if settings is not None:
        with BusRunner(settings) as secured:
            _require(secured, ",".join(settings.connect), settings.root)
            yield secured
        return
    if connect is not None:
        with BusRunner(_settings(root, connect)) as direct:
            _require(direct, connect, root)
            yield direct
        return
    with contextlib.ExitStack() as stack:
        runner: BusRunner | None = None
        try:
            runner = stack.enter_context(BusRunner(_settings(root, local_endpoint())))
            if runner.missing_services():
                runner = None
        except SessionRefused as exc:  # a secured deployment is there: say so, embed nothing
            raise RunControlError(str(exc)) from None
        except ConnectionError:
            runner = None
        if runner is None:
            stack.close()
            endpoint = stack.enter_context(embedded_deployment(root, Path(".cpt/logs/embedded")))
            runner = stack.enter_context(BusRunner(_settings(root, endpoint)))
            _require(runner, endpoint, root)
        else:
            runner.wait_routes()
        yield runner


def _require(runner: BusRunner, endpoint: str, root: str) -> None:
    missing = runner.missing_services()
    if missing:
        raise RunControlError(
            f"no {', '.join(missing)} alive on {endpoint} (root {root}); start the services "
            "with `cpt up`, or use --transport inproc"
        )
    runner.wait_routes()
