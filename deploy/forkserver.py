"""Preforked starts: ``cpt up``'s services forked from one process that has imported them.

Every service of a deployment imports the same heavy modules (pydantic's protocol models,
numpy, numba, zenoh-python): 0.35-0.6 s of CPU a process, six or more processes on two cores,
so a deployment's start was mostly the same imports paid over and over (docs/performance.md,
section 8.6). The supervisor therefore starts one *fork server* beside the router: a fresh
``python -m deploy.forkserver MODULE...`` that imports each service's ``__main__`` once, then
forks a child per request. A forked child is the process ``python -m <module> <args>`` would
be: its own session (``setsid``), /dev/null for stdin, stdout and stderr into the pipe the
supervisor sent with the request, the environment it was given, ``sys.argv`` as ``-m`` sets
it and the title ``python -m <module> <args>`` (what ``ps`` and /proc/<pid>/cmdline show), then
``runpy`` runs the module as ``__main__``. Nothing is opened before the fork: no zenoh session
(its runtime's threads would not survive it), no event loop, no other thread (checked after
the imports, numpy's fork-safe OpenBLAS pool aside; with one, the server forks nothing and
every child is started as before).

The two halves speak over a Unix SOCK_SEQPACKET pair, one JSON message per packet:

- server -> supervisor: ``{"ready": [modules it holds]}`` once, then ``{"started": pid}`` per
  request and ``{"exited": pid, "code": c}`` when it reaps a child (``c`` as asyncio gives it:
  the exit status, or minus the signal that ended it);
- supervisor -> server: ``{"argv": [module, args...], "env": {...}}`` with the write end of the
  child's output pipe passed alongside (SCM_RIGHTS).

A child's lifeline (services/runtime/lifeline.py) is armed right after the fork and names the
fork server, its real parent (so does ``CPT_PARENT_PID`` in its environment); the fork
server's names the supervisor, so a SIGKILLed supervisor still stops everything: the kernel
sends the fork server SIGTERM, which ends it, and then each child SIGTERM. The supervisor
stops the fork server last, once every child it forked has been reaped. ``CPT_FORKSERVER=0``
starts every child by exec, as before; so does a child with its own ``env`` in the deployment
file (a module may read its environment when it is imported, which in the fork server happened
with the deployment's environment, not the child's).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import importlib
import importlib.util
import io
import json
import os
import runpy
import selectors
import signal
import socket
import sys
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from services.runtime.lifeline import PARENT_ENV, die_with, die_with_parent

ENV = "CPT_FORKSERVER"  # "0": every child by exec
READY_TIMEOUT_S = 60.0  # the imports of a slow machine; beyond it, children start by exec
_PACKET = 1 << 20  # a request's JSON (its environment included) fits well inside


def enabled(env: Mapping[str, str] = os.environ) -> bool:
    """Whether ``cpt up`` forks its services (Linux: the lifeline and epoll it relies on)."""
    return sys.platform == "linux" and env.get(ENV, "1") != "0"


def exit_code(status: int) -> int:
    """A wait status as asyncio reports a child's: its exit code, or minus its signal."""
    return os.waitstatus_to_exitcode(status)


def title(argv: Sequence[str]) -> str:
    """The command line a forked child shows: the one it would have been started with."""
    return " ".join([sys.executable, "-m", *argv])


# -- the server (``python -m deploy.forkserver --fd N MODULE...``) -------------------------------
def preload(modules: Sequence[str]) -> list[str]:
    """Import what ``python -m`` would run of each module, a package's ``__main__`` (guarded by
    ``if __name__ == "__main__"``, so nothing runs); the ones that import are the ones this
    server forks."""
    held = []
    for module in modules:
        try:
            spec = importlib.util.find_spec(module)
            package = spec is not None and spec.submodule_search_locations is not None
            importlib.import_module(f"{module}.__main__" if package else module)
        except Exception:  # its children start by exec and say why in their own logs
            traceback.print_exc()
            continue
        held.append(module)
    return held


def threads() -> int:
    """Threads of this process, native ones included (a fork copies only the calling one)."""
    return len(os.listdir("/proc/self/task"))


def serve(sock: socket.socket, modules: Sequence[str]) -> None:
    """Preload, say ready, then fork on each request and report each exit, until the
    supervisor closes its end and every child has been reaped."""
    # numpy's OpenBLAS starts its worker pool on import. That pool is fork-safe: OpenBLAS stops
    # it before a fork (pthread_atfork) and starts it again in a child that needs it.
    import numpy  # noqa: F401

    pool = threads()
    held = preload(modules)
    if threads() > pool:  # something else started a thread: a fork could copy a held lock
        print(f"fork server: {threads() - pool} threads started by the imports; forking nothing")
        held = []
    gc.freeze()  # the imported objects stay out of the children's collections (fewer copies)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # only to wake the selector
    sock.send(json.dumps({"ready": held}).encode())
    sel = selectors.EpollSelector()
    sel.register(sock, selectors.EVENT_READ)
    sel.register(wake_r, selectors.EVENT_READ)
    children: set[int] = set()
    open_ = True
    while open_ or children:
        for key, _ in sel.select():
            if key.fileobj is sock:
                msg, fds, _, _ = socket.recv_fds(sock, _PACKET, 1)
                if not msg:  # the supervisor is done with us
                    sel.unregister(sock)
                    open_ = False
                    for fd in fds:
                        os.close(fd)
                    continue
                req = json.loads(msg)
                server = os.getpid()
                pid = os.fork()
                if pid == 0:
                    die_with(server)  # whatever the module does: the kernel's SIGTERM
                    mine = (sock.fileno(), wake_r, wake_w, sel.fileno())
                    _child(req["argv"], req["env"], fds[0], mine)
                os.close(fds[0])
                children.add(pid)
                sock.send(json.dumps({"started": pid}).encode())
            else:
                with contextlib.suppress(BlockingIOError):
                    os.read(wake_r, 512)
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            children.discard(pid)
            if open_:
                with contextlib.suppress(OSError):
                    sock.send(json.dumps({"exited": pid, "code": exit_code(status)}).encode())


def _child(argv: list[str], env: dict[str, str], out: int, close: Sequence[int]) -> NoReturn:
    """In the forked child: become ``python -m argv[0] argv[1:]`` and run it; never returns."""
    code = 1
    try:
        os.setsid()  # own session, as the supervisor's exec'd children (start_new_session)
        signal.set_wakeup_fd(-1)
        for fd in close:
            os.close(fd)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(out, 1)
        os.dup2(out, 2)
        os.close(null)
        os.close(out)
        # PYTHONUNBUFFERED's streams: every write reaches the log at once.
        sys.stdout = _stream(1)
        sys.stderr = _stream(2)
        import setproctitle

        # Before the environment changes: setproctitle finds the space for the title beside
        # the process's original environment block, which clearing it would unmap from libc.
        setproctitle.setproctitle(title(argv))
        os.environ.clear()
        os.environ.update(env)
        os.environ[PARENT_ENV] = str(os.getppid())  # the lifeline's parent: this server
        sys.argv = ["-m", *argv[1:]]  # run_module puts the module's path in argv[0]
        runpy.run_module(argv[0], run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:
            print(exc.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)


def _stream(fd: int) -> io.TextIOWrapper:
    raw = io.FileIO(fd, "w", closefd=False)
    return io.TextIOWrapper(raw, encoding="utf-8", errors="backslashreplace", write_through=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2 or args[0] != "--fd" or not args[1].isdigit():
        print("usage: python -m deploy.forkserver --fd N MODULE...", file=sys.stderr)
        return 2
    die_with_parent()  # a SIGKILLed supervisor must not leave us (and so our children) behind
    sock = socket.socket(fileno=int(args[1]))
    serve(sock, args[2:])
    return 0


# -- the supervisor's side ----------------------------------------------------------------------
class Forked:
    """A child the fork server forked, with the part of ``asyncio.subprocess.Process`` that
    the supervisor uses: ``pid``, ``returncode``, ``stdout``, ``wait``, ``send_signal``, ``kill``."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self.stdout: asyncio.StreamReader | None = None
        self._done: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        # A pidfd names this process and no later one that reuses its pid.
        self._pidfd: int | None = None
        with contextlib.suppress(OSError, AttributeError):
            self._pidfd = os.pidfd_open(pid)

    def exited(self, code: int) -> None:
        if self.returncode is None:
            self.returncode = code
            if self._pidfd is not None:
                os.close(self._pidfd)
                self._pidfd = None
            self._done.set_result(code)

    async def wait(self) -> int:
        code: int = await asyncio.shield(self._done)
        return code

    def send_signal(self, sig: int) -> None:
        if self.returncode is not None:
            raise ProcessLookupError(self.pid)
        if self._pidfd is not None:
            signal.pidfd_send_signal(self._pidfd, sig)
        else:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The supervisor's handle on a running fork server (``start``, then ``spawn``, ``close``)."""

    def __init__(self, proc: asyncio.subprocess.Process, sock: socket.socket, held: list[str]):
        self.proc = proc
        self.held = frozenset(held)
        self._sock = sock
        self._lock = asyncio.Lock()
        self._started: asyncio.Future[Forked] | None = None
        self._children: dict[int, Forked] = {}
        self._reader = asyncio.ensure_future(self._read())

    @classmethod
    async def start(
        cls, modules: Sequence[str], env: Mapping[str, str], log: Path
    ) -> ForkServer | None:
        """A fork server holding ``modules`` (imported with ``env``), or None if it cannot
        start or say ready within ``READY_TIMEOUT_S`` (then children start by exec)."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        loop = asyncio.get_running_loop()
        out = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        try:
            proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "deploy.forkserver",
                "--fd",
                str(theirs.fileno()),
                *modules,
                pass_fds=(theirs.fileno(),),
                stdin=asyncio.subprocess.DEVNULL,
                stdout=out,
                stderr=asyncio.subprocess.STDOUT,
                env=dict(env),
                start_new_session=True,
            )
        finally:
            os.close(out)
            theirs.close()
        ours.setblocking(False)
        held: list[str] | None = None
        try:
            async with asyncio.timeout(READY_TIMEOUT_S):
                msg = await loop.sock_recv(ours, _PACKET)
            held = list(json.loads(msg)["ready"]) if msg else None
        except (TimeoutError, ValueError, KeyError, TypeError):
            pass
        except BaseException:  # cancelled (the deployment stops before it is ready)
            ours.close()
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            raise
        if held is None:
            ours.close()
            await _end(proc)
            return None
        return cls(proc, ours, held)

    def holds(self, module: str) -> bool:
        return module in self.held and not self._reader.done()

    async def spawn(self, argv: Sequence[str], env: Mapping[str, str]) -> Forked:
        """Fork ``python -m argv[0] argv[1:]`` with ``env``; its output on ``stdout``."""
        loop = asyncio.get_running_loop()
        r, w = os.pipe()
        async with self._lock:
            self._started = loop.create_future()
            try:
                req = json.dumps({"argv": list(argv), "env": dict(env)}).encode()
                socket.send_fds(self._sock, [req], [w])
            finally:
                os.close(w)
            try:
                child = await self._started
            except BaseException:
                os.close(r)
                raise
        reader = asyncio.StreamReader(loop=loop)
        await loop.connect_read_pipe(
            lambda: asyncio.StreamReaderProtocol(reader, loop=loop), os.fdopen(r, "rb", 0)
        )
        child.stdout = reader
        return child

    async def _read(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            while msg := await loop.sock_recv(self._sock, _PACKET):
                m: dict[str, Any] = json.loads(msg)
                if "started" in m:
                    child = Forked(int(m["started"]))
                    self._children[child.pid] = child
                    if self._started is not None and not self._started.done():
                        self._started.set_result(child)
                elif "exited" in m:
                    gone = self._children.pop(int(m["exited"]), None)
                    if gone is not None:
                        gone.exited(int(m["code"]))
        except OSError:
            pass
        finally:
            # The server is gone: its children got SIGTERM from their lifelines. Say so to
            # whoever waits on them, and to a spawn under way.
            for child in self._children.values():
                child.exited(-signal.SIGTERM)
            self._children.clear()
            if self._started is not None and not self._started.done():
                self._started.set_exception(RuntimeError("the fork server exited"))

    async def close(self) -> None:
        """After every child has stopped: the server exits once it has reaped them."""
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_WR)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(5.0):
                await self._reader
        self._sock.close()
        await _end(self.proc)


async def _end(proc: asyncio.subprocess.Process) -> None:
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(5.0):
            await proc.wait()
            return
    with contextlib.suppress(ProcessLookupError):
        proc.kill()
    await proc.wait()


if __name__ == "__main__":
    sys.exit(main())
