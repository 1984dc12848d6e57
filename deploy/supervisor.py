"""The supervisor behind ``cpt up``: child processes, readiness by liveliness, restarts, stop.

Each instance of the deployment is one ``python -m <module>`` child whose stdout and stderr go to
``<log_dir>/<service>-<id>.log``: the router started by exec, the services forked from the fork
server that has imported them once (deploy/forkserver.py; by exec with ``CPT_FORKSERVER=0``). A child counts as running once its liveliness token
``<root>/v1/alive/<service>/<id>`` is seen on the bus (not when the process exists). A child that
exits is restarted after an exponential backoff (0.5 s doubling to 30 s, reset once it has run
for a minute); after five failures in a row the whole deployment stops with an error rather
than flapping forever. Stopping sends SIGTERM to every service, then to the router, and SIGKILL
to whatever outlives its shutdown bound. Children run in their own sessions (a terminal's Ctrl-C
reaches only the supervisor); if the supervisor itself is SIGKILLed, each child gets SIGTERM
from the kernel and stops (``services.runtime.lifeline``). A token already alive under a
child's key before it starts (another deployment, or orphans) stops the deployment with a
message naming them, rather than starting a second copy.
"""

from __future__ import annotations

import asyncio
import codecs
import contextlib
import logging
import logging.handlers
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from deploy import forkserver
from deploy.deployment import ROUTER, Deployment, Instance
from deploy.forkserver import Forked, ForkServer
from services.runtime import Membership, ServiceContext
from services.runtime.lifeline import parent_env

BACKOFF_FIRST_S = 0.5
BACKOFF_MAX_S = 30.0
HEALTHY_AFTER_S = 60.0  # a child that ran this long starts its backoff from the beginning again
MAX_FAILURES = 5  # consecutive failures before the deployment gives up
KILL_MARGIN_S = 3.0  # beyond a child's shutdown_s before SIGKILL
LOG_MAX_BYTES = 16 * 1024 * 1024  # a child's log file rotates beyond this size
LOG_BACKUPS = 3  # rotated files kept (<name>.log.1 .. .3)
# Imported first by the fork server, in this order (``served_modules`` says why).
IMPORTED_FIRST = {"services.runtime.router": 0, "services.world_sim": 1}


class DeployFailed(RuntimeError):
    """A child cannot be kept running; the message says which and where its log is."""


@dataclass
class Child:
    inst: Instance
    argv: list[str]
    log_path: Path
    key: str
    proc: asyncio.subprocess.Process | Forked | None = None
    started_at: float = 0.0
    starts: int = 0
    failures: int = 0
    first_alive: asyncio.Event = field(default_factory=asyncio.Event)
    failed: BaseException | None = None
    log: RotatingLog | None = None  # the child's output, rotated by size
    pump: asyncio.Future[None] | None = None  # copies the child's output into ``log``

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None


def served_modules(d: Deployment) -> list[str]:
    """What the fork server imports, in its order: the router's module (the supervisor has
    its imports already, and every other service waits for the router), then the world's,
    then the deployment's order. The world's imports hold nearly all of the others' (numpy,
    the protocol's models, zenoh, the runtime), which then take 0.02-0.06 s each, and its
    child loads the compiled kernels after its start, which a first run waits for
    (docs/performance.md, section 8.8)."""
    return sorted(
        dict.fromkeys(i.spec.module for i in d.instances()),
        key=lambda m: IMPORTED_FIRST.get(m, len(IMPORTED_FIRST)),
    )


def early_fork_server(d: Deployment, log_dir: Path) -> forkserver.Early | None:
    """The fork server forked now, while ``cpt up`` is one thread and before its session
    opens (deploy/forkserver.py, ``fork_server``), the routers asked of it at once (forked
    while it imports the services' modules); None if it forks nothing, or if this process has
    threads already (something it imported started one): then ``run`` starts the server by
    exec."""
    modules = served_modules(d)
    if not modules or not forkserver.enabled() or forkserver.threads() != 1:
        return None
    log_dir.mkdir(parents=True, exist_ok=True)
    early = forkserver.fork_server(modules, Supervisor._env(), log_dir / "forkserver.log")
    for inst in d.instances():
        if inst.service == ROUTER and not inst.spec.env:  # as ``Supervisor._forked`` asks
            early.ask(inst.argv(d), Supervisor._env())
    return early


class Supervisor:
    def __init__(
        self,
        d: Deployment,
        ctx: ServiceContext,
        log_dir: Path,
        say: Callable[[str], None],
        early: forkserver.Early | None = None,
    ) -> None:
        self.d = d
        self.ctx = ctx
        self.log_dir = log_dir
        self.say = say
        self._early = early  # a fork server already forked, adopted by ``run``
        self.stopping = False
        self._forks: asyncio.Future[ForkServer] | None = None
        self.children = [
            Child(
                inst,
                inst.argv(d),
                log_dir / f"{inst.service}-{inst.instance}.log",
                ctx.keys.alive(inst.spec.alive_as or inst.service, inst.instance),
            )
            for inst in d.instances()
        ]

    # -- the whole deployment ---------------------------------------------------------------
    async def run(self, ready: Callable[[list[Child]], None]) -> None:
        """Start everything, call ``ready`` once all are alive, keep them running until cancelled."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        modules = served_modules(self.d)
        if self._early is not None:
            self._forks = asyncio.get_running_loop().create_future()
            self._forks.set_result(ForkServer.adopt(self._early))
        elif modules and forkserver.enabled():
            # None forked before the loop: one by exec, the services' imports once.
            self._forks = asyncio.ensure_future(
                ForkServer.start(modules, self._env(), self.log_dir / "forkserver.log")
            )
        try:
            async with self.ctx.bus.membership() as view, asyncio.TaskGroup() as tg:
                routers = [c for c in self.children if c.inst.service == ROUTER]
                others = [c for c in self.children if c.inst.service != ROUTER]
                for group in (routers, others):
                    clash = sorted(c.inst.label for c in group if c.key in view.alive)
                    if clash:
                        raise DeployFailed(
                            f"already alive on {self.d.deployment.router}: {', '.join(clash)}; "
                            "another deployment runs these ids, or the orphans of a `cpt up` "
                            "that was killed: `cpt status` lists them; stop them or pick other ids"
                        )
                    for c in group:
                        tg.create_task(self._keep(c, view), name=f"keep {c.inst.label}")
                    await self._wait_first_alive(group)
                ready(self.children)
        finally:
            self.stopping = True
            await self.stop_all()

    async def _wait_first_alive(self, group: list[Child]) -> None:
        for c in group:
            await c.first_alive.wait()
            if c.failed is not None:
                raise DeployFailed(str(c.failed))

    # -- one child ----------------------------------------------------------------------------
    async def _keep(self, c: Child, view: Membership) -> None:
        backoff = BACKOFF_FIRST_S
        while not self.stopping:
            await self._start(c)
            became_alive = await self._await_alive(c, view)
            code: int | None
            if became_alive:
                if not c.first_alive.is_set():
                    c.first_alive.set()
                code = await self._proc(c).wait()
            else:
                code = self._proc(c).returncode
                if code is None:  # alive never seen within the bound: end it, count a failure
                    self.say(
                        f"{c.inst.label} did not come alive within {c.inst.spec.ready_timeout_s} s; stopping it"
                    )
                    code = await self._terminate(c)
            await _drain(c)  # its last words are in the log before anyone reads it
            if self.stopping:
                return
            ran_s = time.monotonic() - c.started_at
            c.failures = 0 if ran_s >= HEALTHY_AFTER_S else c.failures + 1
            if ran_s >= HEALTHY_AFTER_S:
                backoff = BACKOFF_FIRST_S
            tail = _tail(c.log_path)
            self.ctx.log.warning(
                "child exited",
                extra={
                    "child": c.inst.label,
                    "code": code,
                    "ran_s": round(ran_s, 2),
                    "log": str(c.log_path),
                },
            )
            if not c.inst.spec.restart:
                self.say(f"{c.inst.label} exited with code {code}; restart is off for it")
                c.first_alive.set()
                return
            if c.failures >= MAX_FAILURES:
                c.failed = DeployFailed(
                    f"{c.inst.label} failed {c.failures} times in a row (last exit code {code}); "
                    f"see {c.log_path}:\n{tail}"
                )
                c.first_alive.set()
                raise c.failed
            self.say(
                f"{c.inst.label} exited with code {code} after {ran_s:.1f} s; restarting in {backoff:.1f} s (log {c.log_path})"
            )
            with contextlib.suppress(TimeoutError):
                await view.wait_gone(c.key, timeout_s=2.0)
            await asyncio.sleep(backoff)  # the backoff itself: a deliberate wait, not a poll
            backoff = min(backoff * 2, BACKOFF_MAX_S)

    @staticmethod
    def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
        # parent_env: the child dies with this supervisor, even if it is SIGKILLed (lifeline).
        return {**os.environ, **(extra or {}), "PYTHONUNBUFFERED": "1", **parent_env()}

    async def _forked(self, c: Child, env: dict[str, str]) -> Forked | None:
        """The child forked by the fork server (the router's first start asked of it already:
        ``early_fork_server``); None if it is to be started by exec: a child with an
        environment of its own (a module may read it on import), a module the server refused
        or a server that is gone."""
        if self._forks is None or c.inst.spec.env:
            return None
        try:
            forks = await asyncio.shield(self._forks)
        except (OSError, asyncio.CancelledError):
            if not self._forks.done():
                raise  # we are the ones cancelled
            return None
        if not forks.holds(c.inst.spec.module):
            return None
        return await forks.spawn(c.argv, env)

    async def _start(self, c: Child) -> None:
        env = self._env(c.inst.spec.env)
        if c.log is None:
            c.log = RotatingLog(c.log_path)
        c.proc = await self._forked(c, env)
        how = "forked" if c.proc is not None else "exec"
        c.log.write(
            f"\n=== cpt up: start {c.starts + 1} of {c.inst.label} ({how}): "
            f"python -m {' '.join(c.argv)}\n"
        )
        if c.proc is None:
            c.proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                *c.argv,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.STDOUT,
                env=env,
                # Own session: a Ctrl-C in the terminal reaches only the supervisor, which
                # then stops the services before the router, each exactly once.
                start_new_session=True,
            )
        assert c.proc.stdout is not None
        c.pump = asyncio.ensure_future(_pump(c.proc.stdout, c.log))
        c.starts += 1
        c.started_at = time.monotonic()
        self.ctx.log.info(
            "child started",
            extra={"child": c.inst.label, "pid": c.proc.pid, "start": c.starts, "how": how},
        )

    async def _await_alive(self, c: Child, view: Membership) -> bool:
        """True once the child's token is seen; False if it exits first or the bound passes."""
        alive = asyncio.ensure_future(view.wait_alive(c.key, timeout_s=c.inst.spec.ready_timeout_s))
        exited = asyncio.ensure_future(self._proc(c).wait())
        try:
            await asyncio.wait({alive, exited}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in (alive, exited):
                t.cancel()
            await asyncio.gather(alive, exited, return_exceptions=True)
        ok = alive.done() and not alive.cancelled() and alive.exception() is None
        if ok:
            self.ctx.log.info(
                "child alive", extra={"child": c.inst.label, "pid": c.pid, "token": c.key}
            )
        return ok and self._proc(c).returncode is None

    @staticmethod
    def _proc(c: Child) -> asyncio.subprocess.Process | Forked:
        assert c.proc is not None
        return c.proc

    async def _terminate(self, c: Child) -> int:
        proc = self._proc(c)
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            try:
                async with asyncio.timeout(c.inst.spec.shutdown_s + KILL_MARGIN_S):
                    await proc.wait()
            except TimeoutError:
                self.say(f"{c.inst.label} (pid {proc.pid}) outlived its shutdown bound; killing it")
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                await proc.wait()
        assert proc.returncode is not None
        return proc.returncode

    async def stop_all(self) -> None:
        """SIGTERM the services (together), then the router; SIGKILL any that overrun."""
        running = [c for c in self.children if c.proc is not None and c.proc.returncode is None]
        for group in (
            [c for c in running if c.inst.service != ROUTER],
            [c for c in running if c.inst.service == ROUTER],
        ):
            codes = await asyncio.gather(*(self._terminate(c) for c in group))
            for c, code in zip(group, codes, strict=True):
                await _drain(c)
                self.ctx.log.info("child stopped", extra={"child": c.inst.label, "code": code})
        for c in self.children:
            await _drain(c)
            if c.log is not None:
                c.log.close()
        forks, self._forks = self._forks, None
        if forks is not None:  # last: it reports the exits of the children it forked
            if not forks.done():  # stopped before it was ready
                forks.cancel()
            (server,) = await asyncio.gather(forks, return_exceptions=True)
            if isinstance(server, ForkServer):
                await server.close()


class RotatingLog:
    """A child's log file, rotated by size: ``<name>.log`` up to LOG_MAX_BYTES, then renamed
    ``<name>.log.1`` (up to LOG_BACKUPS old files), so a flood of output cannot fill the disk.
    The stdlib's RotatingFileHandler, fed the child's output as is."""

    def __init__(self, path: Path) -> None:
        self.handler = logging.handlers.RotatingFileHandler(
            path, maxBytes=LOG_MAX_BYTES, backupCount=LOG_BACKUPS, encoding="utf-8"
        )
        self.handler.terminator = ""
        self.handler.setFormatter(logging.Formatter("%(message)s"))
        self._decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")

    def write(self, text: str) -> None:
        self.handler.emit(logging.makeLogRecord({"msg": text, "args": None}))

    def feed(self, data: bytes) -> None:
        text = self._decoder.decode(data)
        if text:
            self.write(text)

    def close(self) -> None:
        self.handler.close()


async def _drain(c: Child) -> None:
    """Wait (briefly) for a child's output to reach its log after the child exited."""
    pump, c.pump = c.pump, None
    if pump is None:
        return
    # Something else holding the pipe open: wait_for cancels the copy after the bound.
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(pump, timeout=2.0)


async def _pump(stream: asyncio.StreamReader, log: RotatingLog) -> None:
    """Copy a child's output to its log until the child closes it (exits)."""
    while data := await stream.read(65536):
        log.feed(data)


def _tail(path: Path, lines: int = 12) -> str:
    try:
        text = path.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join("    " + t for t in text[-lines:])


def table(children: list[Child], d: Deployment) -> str:
    rows = [("SERVICE", "ID", "PID", "TOKEN", "LOG")]
    rows += [
        (c.inst.service, c.inst.instance, str(c.pid), c.key, str(c.log_path)) for c in children
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  " + "  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in rows
    ]
    return "\n".join(lines)
