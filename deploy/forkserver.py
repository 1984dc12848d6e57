"""Preforked starts: ``cpt up``'s services forked from one process that has imported them.

Every service of a deployment imports the same heavy modules (pydantic's protocol models,
numpy, numba, zenoh-python): 0.35-0.6 s of CPU a process, six or more processes on two cores,
so a deployment's start was mostly the same imports paid over and over (docs/performance.md,
section 8.6). The supervisor therefore starts one *fork server*: a process that imports each
service's ``__main__`` (and the router's module) once, then forks a child per request, the
router's first. A forked child is the process ``python -m <module> <args>`` would
be: its own session (``setsid``), /dev/null for stdin, stdout and stderr into the pipe the
supervisor sent with the request, the environment it was given, ``sys.argv`` as ``-m`` sets
it and the title ``python -m <module> <args>`` (what ``ps`` and /proc/<pid>/cmdline show), then
``runpy`` runs the module as ``__main__``. Nothing is opened before the fork: no zenoh session
(its runtime's threads would not survive it), no event loop, no other thread (checked at each
fork, numpy's fork-safe OpenBLAS pool aside; once an import has started one, the server refuses
every later child, which is then started by exec).

``cpt up`` forks the server from itself (``fork_server``), before it opens its own session,
while it is still one thread: the server then has the supervisor's imports already (pydantic,
the protocol's models, zenoh, the runtime: 0.3 s of a service's 0.5 s), needs no interpreter
start, and a deployment's services are ready 0.4-0.5 s sooner (docs/performance.md, section
8.8). ``ForkServer.start`` runs it as ``python -m deploy.forkserver`` instead (a process with
threads cannot fork safely).

The two halves speak over a Unix SOCK_SEQPACKET pair, one JSON message per packet:

- supervisor -> server: ``{"id": n, "argv": [module, args...], "env": {...}}`` with the write
  end of the child's output pipe passed alongside (SCM_RIGHTS);
- server -> supervisor: ``{"started": pid, "id": n}`` once the request's module is imported
  and the child forked, or ``{"refused": n, "why": ...}`` (the module did not import, or a
  thread appeared: the supervisor then starts that child by exec), and ``{"exited": pid,
  "code": c}`` when it reaps a child (``c`` as asyncio gives it: the exit status, or minus the
  signal that ended it).

The server imports the modules one after the other in the supervisor's order and forks each
child as soon as its module is in. The supervisor puts the world's module first: its imports
hold nearly all of the others', so theirs then take a few hundredths of a second each, and the
simulator's own warm-up (loading its compiled kernels, which a first run waits for) starts
while the other services are still starting.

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
import itertools
import json
import os
import runpy
import selectors
import signal
import socket
import sys
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from services.runtime.lifeline import PARENT_ENV, die_with, die_with_parent

ENV = "CPT_FORKSERVER"  # "0": every child by exec
READY_TIMEOUT_S = 60.0  # a child's imports on a slow machine; beyond it the server is ended
_PACKET = 1 << 20  # a request's JSON (its environment included) fits well inside


def enabled(env: Mapping[str, str] = os.environ) -> bool:
    """Whether ``cpt up`` forks its services (Linux: the lifeline and epoll it relies on)."""
    return sys.platform == "linux" and env.get(ENV, "1") != "0"


def title(argv: Sequence[str]) -> str:
    """The command line a forked child shows: the one it would have been started with."""
    return " ".join([sys.executable, "-m", *argv])


# -- the server (``python -m deploy.forkserver --fd N MODULE...``) -------------------------------
def preload(module: str) -> bool:
    """Import what ``python -m`` would run of ``module``, a package's ``__main__`` (guarded by
    ``if __name__ == "__main__"``, so nothing runs); True if it imported (then its children
    are forked)."""
    try:
        spec = importlib.util.find_spec(module)
        package = spec is not None and spec.submodule_search_locations is not None
        importlib.import_module(f"{module}.__main__" if package else module)
    except Exception:  # its children start by exec and say why in their own logs
        traceback.print_exc()
        return False
    return True


def threads() -> int:
    """Threads of this process, native ones included (a fork copies only the calling one)."""
    return len(os.listdir("/proc/self/task"))


def serve(sock: socket.socket, modules: Sequence[str]) -> None:
    """Import the modules one after the other, in the given order, forking each request as
    soon as its module is in (a later module's children need not wait for it); report each
    exit; until the supervisor closes its end and every child has been reaped."""
    # numpy's OpenBLAS starts its worker pool on import. That pool is fork-safe: OpenBLAS stops
    # it before a fork (pthread_atfork) and starts it again in a child that needs it.
    import numpy  # noqa: F401

    pool = threads()
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # only to wake the selector
    sock.setblocking(False)
    sel = selectors.EpollSelector()
    sel.register(sock, selectors.EVENT_READ)
    sel.register(wake_r, selectors.EVENT_READ)
    todo, held = list(modules), set[str]()
    waiting: list[tuple[dict[str, Any], int]] = []  # requests whose module is still to import
    children: set[int] = set()
    open_ = True

    def send(msg: dict[str, Any]) -> None:
        with contextlib.suppress(OSError):  # the supervisor is gone: nothing to tell
            sock.send(json.dumps(msg).encode())

    def fork(req: dict[str, Any], out: int) -> None:
        module = req["argv"][0]
        why = (
            f"{module} did not import (this server's log says why)"
            if module not in held
            else f"{threads() - pool} threads started by the imports: forking is unsafe"
            if threads() > pool
            else None
        )
        if why is not None:
            os.close(out)
            send({"refused": req["id"], "why": why})
            return
        server = os.getpid()
        pid = os.fork()
        if pid == 0:
            die_with(server)  # whatever the module does: the kernel's SIGTERM
            _child(req["argv"], req["env"], out, (sock.fileno(), wake_r, wake_w, sel.fileno()))
        os.close(out)
        children.add(pid)
        send({"started": pid, "id": req["id"]})

    while open_ or children:
        for key, _ in sel.select(0 if todo and open_ else None):
            if key.fileobj is not sock:
                with contextlib.suppress(BlockingIOError):
                    os.read(wake_r, 512)
                continue
            while open_:  # every request queued on the socket
                try:
                    msg, fds, _, _ = socket.recv_fds(sock, _PACKET, 1)
                except BlockingIOError:
                    break
                if not msg:  # the supervisor is done with us
                    sel.unregister(sock)
                    open_ = False
                    for fd in fds:
                        os.close(fd)
                    break
                req = json.loads(msg)
                if req["argv"][0] in todo:
                    waiting.append((req, fds[0]))
                else:
                    fork(req, fds[0])
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            children.discard(pid)
            if open_:
                # As asyncio reports a child's end: its exit code, or minus its signal.
                send({"exited": pid, "code": os.waitstatus_to_exitcode(status)})
        if todo and open_:
            module = todo.pop(0)
            if preload(module):
                held.add(module)
            gc.freeze()  # the imported objects stay out of the children's collections
            for req, out in [w for w in waiting if w[0]["argv"][0] == module]:
                waiting.remove((req, out))
                fork(req, out)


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
        _become(argv, env, out)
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


def _become(argv: list[str], env: dict[str, str], out: int) -> None:
    """(A forked process.) /dev/null on stdin, ``out`` on stdout and stderr, the title
    ``python -m argv...`` and ``env`` as the environment: what an exec would have given it."""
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

    # Before the environment changes: setproctitle finds the space for the title beside the
    # process's original environment block, which clearing it would unmap from libc.
    setproctitle.setproctitle(title(argv))
    os.environ.clear()
    os.environ.update(env)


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


def fork_server(modules: Sequence[str], env: Mapping[str, str], log: Path) -> Early:
    """The server forked from this process, to import ``modules`` in this order (with ``env``),
    its output in ``log``. The caller must be one thread (checked): a fork copies only the
    calling one, and the server forks again. Its end is reaped by ``ForkServer.adopt``."""
    if threads() != 1:
        raise RuntimeError(f"{threads()} threads: this process cannot fork a fork server")
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    out = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    for stream in (sys.stdout, sys.stderr):  # nothing buffered here is written twice
        with contextlib.suppress(Exception):
            stream.flush()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            ours.close()
            _server_child(theirs, list(modules), dict(env), out)
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            os._exit(code)
    os.close(out)
    theirs.close()
    ours.setblocking(False)
    return Early(pid, ours, list(modules))


def _server_child(sock: socket.socket, modules: list[str], env: dict[str, str], out: int) -> None:
    """In the forked server: what ``python -m deploy.forkserver`` would be, then ``serve``."""
    os.setsid()  # as ``start_new_session``: a Ctrl-C of the terminal reaches the supervisor only
    os.closerange(3, min(sock.fileno(), out))  # the supervisor's other files: pipes, its log
    os.closerange(min(sock.fileno(), out) + 1, max(sock.fileno(), out))
    os.closerange(max(sock.fileno(), out) + 1, os.sysconf("SC_OPEN_MAX"))
    _become(["deploy.forkserver", *modules], env, out)
    die_with_parent()  # a SIGKILLed supervisor must not leave us (and so our children) behind
    serve(sock, modules)


@dataclass
class Early:
    """A fork server forked before the event loop runs (``fork_server``), to be adopted, and
    the children asked of it already (``ask``), to be claimed by ``ForkServer.spawn``."""

    pid: int
    sock: socket.socket
    modules: list[str]
    asked: dict[tuple[str, ...], tuple[int, int]] = field(default_factory=dict)  # argv: id, out

    def ask(self, argv: Sequence[str], env: Mapping[str, str]) -> None:
        """Ask for ``python -m argv[0] argv[1:]`` now (the router: it is forked as soon as its
        module is in, while the server imports the others); ``spawn(argv, ...)`` claims it."""
        ident = len(self.asked)
        r, w = os.pipe()
        try:
            req = json.dumps({"id": ident, "argv": list(argv), "env": dict(env)}).encode()
            socket.send_fds(self.sock, [req], [w])
        except OSError:
            os.close(r)
            raise
        finally:
            os.close(w)
        self.asked[tuple(argv)] = (ident, r)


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

    def __init__(
        self, proc: asyncio.subprocess.Process | Forked, sock: socket.socket, modules: list[str]
    ):
        self.proc = proc
        self.modules = frozenset(modules)
        self._sock = sock
        self._ids = itertools.count()
        self._asked: dict[int, asyncio.Future[Forked | None]] = {}
        self._children: dict[int, Forked] = {}
        self._reader = asyncio.ensure_future(self._read())
        self._reaper: asyncio.Future[None] | None = None  # a server forked from here: its wait
        self._early: dict[tuple[str, ...], tuple[int, int]] = {}  # asked before: id, output

    @classmethod
    async def start(cls, modules: Sequence[str], env: Mapping[str, str], log: Path) -> ForkServer:
        """A fork server importing ``modules`` in this order (with ``env``), its output in
        ``log``. It forks a child once the child's module is in."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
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
        except BaseException:
            ours.close()
            raise
        finally:
            os.close(out)
            theirs.close()
        ours.setblocking(False)
        return cls(proc, ours, list(modules))

    @classmethod
    def adopt(cls, early: Early) -> ForkServer:
        """The handle on a server ``fork_server`` forked (on the running loop): its exit is
        reaped here, in a thread waiting on it alone."""
        proc = Forked(early.pid)

        async def reap() -> None:
            _, status = await asyncio.to_thread(os.waitpid, early.pid, 0)
            proc.exited(os.waitstatus_to_exitcode(status))

        server = cls(proc, early.sock, early.modules)
        server._reaper = asyncio.ensure_future(reap())
        loop = asyncio.get_running_loop()
        server._ids = itertools.count(len(early.asked))
        for argv, (ident, out) in early.asked.items():
            server._asked[ident] = loop.create_future()
            server._early[argv] = (ident, out)
        return server

    def holds(self, module: str) -> bool:
        """Whether a child of ``module`` can be asked of this server (it may still refuse)."""
        return module in self.modules and not self._reader.done()

    async def spawn(self, argv: Sequence[str], env: Mapping[str, str]) -> Forked | None:
        """Fork ``python -m argv[0] argv[1:]`` with ``env``, its output on ``stdout``; None if
        the server refuses (the module did not import, a thread appeared) or is gone: then the
        child is to be started by exec. A server that does not answer within
        ``READY_TIMEOUT_S`` is ended, so that it can never fork a child started otherwise."""
        loop = asyncio.get_running_loop()
        child: Forked | None
        early = self._early.pop(tuple(argv), None)
        if early is not None:  # asked before the loop ran (Early.ask)
            ident, r = early
            asked = self._asked[ident]
        else:
            ident = next(self._ids)
            asked = loop.create_future()
            self._asked[ident] = asked
            r, w = os.pipe()
            try:
                req = json.dumps({"id": ident, "argv": list(argv), "env": dict(env)}).encode()
                socket.send_fds(self._sock, [req], [w])
            except OSError:  # the server is gone
                asked.set_result(None)
            finally:
                os.close(w)
        try:
            try:
                async with asyncio.timeout(READY_TIMEOUT_S):
                    child = await asyncio.shield(asked)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    self.proc.kill()
                child = None
        except BaseException:
            os.close(r)
            raise
        finally:
            self._asked.pop(ident, None)
        if child is None:
            os.close(r)
            return None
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
                    self._answer(int(m["id"]), child)
                elif "refused" in m:
                    self._answer(int(m["refused"]), None)
                elif "exited" in m:
                    gone = self._children.pop(int(m["exited"]), None)
                    if gone is not None:
                        gone.exited(int(m["code"]))
        except OSError:
            pass
        finally:
            # The server is gone: its children got SIGTERM from their lifelines. Say so to
            # whoever waits on them; a spawn under way starts its child by exec.
            for child in self._children.values():
                child.exited(-signal.SIGTERM)
            self._children.clear()
            for ident in list(self._asked):
                self._answer(ident, None)

    def _answer(self, ident: int, child: Forked | None) -> None:
        asked = self._asked.get(ident)
        if asked is not None and not asked.done():
            asked.set_result(child)

    async def close(self) -> None:
        """After every child has stopped: the server exits once it has reaped them (a child
        asked early and never claimed, on a failed start, is stopped here)."""
        for ident, out in self._early.values():
            os.close(out)
            asked = self._asked.pop(ident, None)
            child = asked.result() if asked is not None and asked.done() else None
            if child is not None:
                with contextlib.suppress(ProcessLookupError):
                    child.send_signal(signal.SIGTERM)
        self._early.clear()
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_WR)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(5.0):
                await self._reader
        self._sock.close()
        await _end(self.proc)


async def _end(proc: asyncio.subprocess.Process | Forked) -> None:
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(5.0):
            await proc.wait()
            return
    with contextlib.suppress(ProcessLookupError):
        proc.kill()
    await proc.wait()


if __name__ == "__main__":
    sys.exit(main())
