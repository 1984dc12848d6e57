"""Shared fixtures: free ports, a router process, service processes, bus settings for tests.

Reuse them from any test (no import needed, pytest finds them):

- ``free_port()`` (a plain function, import it: ``from conftest import free_port``) and the
  ``port`` fixture: a free TCP port on 127.0.0.1 (never 7447: others run tests at the same time).
- ``router``: a ``python -m services.runtime.router`` process on a free port, started once per
  test and stopped after it; ``router.endpoint`` is ``tcp/127.0.0.1:<port>``.
- ``bus_settings(endpoint, mode="peer")``: ``SessionSettings`` for a session joined to it.
- ``missing(reason)``: a test cannot run for want of something the machine lacks (root,
  ``/dev/net/tun``, Debian's chromium): skipped, saying why, on a developer's machine; failed
  under CI (``CI`` set, as CI services do), where ``.ci/run`` provides it, so nothing is silently
  left untested there. Under CI Hypothesis is derandomized (the same examples every run).
- ``spawn``: start ``python -m <module> <args>`` (``cwd=`` optional) and wait until it logs
  ``alive`` (its liveliness token is declared); ``wait_alive=False`` to skip; every process is
  stopped (SIGTERM, then SIGKILL) at teardown. ``sp.wait_log("msg")`` waits for a log line.

Option ``--regen-golden`` rewrites ``tests/golden/*.msgpack`` from the examples (deliberately).
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NoReturn

import pytest
from hypothesis import settings as hypothesis_settings

from services.runtime import SessionSettings

REPO = Path(__file__).resolve().parent.parent
GOLDEN_DIR = Path(__file__).resolve().parent / "golden"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--regen-golden",
        action="store_true",
        default=False,
        help="rewrite tests/golden/*.msgpack from the current encoder (review the diff!)",
    )


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, read, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def under_ci() -> bool:
    return os.environ.get("CI", "").lower() not in ("", "0", "false")


# Under CI Hypothesis draws the same examples every run (derandomize: seeded from each test), so
# whether CI is green does not depend on the day's draw; a developer's runs keep exploring anew
# (and so found two test models that disagreed with their core in the last bit of a float).
hypothesis_settings.register_profile("ci", derandomize=True)
if under_ci():
    hypothesis_settings.load_profile("ci")


def missing(reason: str) -> NoReturn:
    """Skip the test, or fail it under CI (see the module's docstring)."""
    if under_ci():
        pytest.fail(f"{reason}: CI must provide it (.ci/run installs it and runs as root)")
    pytest.skip(reason)


def listening_sockets(pid: int) -> set[tuple[str, int]]:
    """The TCP (v4 and v6) sockets process ``pid`` listens on, as (address, port), read from
    /proc: the socket inodes among its open files, matched against /proc/<pid>/net/tcp{,6}."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out: set[tuple[str, int]] = set()
    for table, width in (("tcp", 4), ("tcp6", 16)):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            local, state, inode = cols[1], cols[3], cols[9]
            if state != "0A" or inode not in inodes:  # 0A: TCP_LISTEN
                continue
            addr_hex, port_hex = local.split(":")
            raw = bytes.fromhex(addr_hex)
            # /proc prints each 32-bit word in host (little-endian) order
            words = b"".join(raw[i : i + 4][::-1] for i in range(0, width, 4))
            out.add((str(ipaddress.ip_address(words)), int(port_hex, 16)))
    return out


@pytest.fixture
def port() -> int:
    return free_port()


def bus_settings(endpoint: str | None = None, mode: str = "peer", **kw: object) -> SessionSettings:
    """Loopback settings for a test session; with no endpoint, a peer that connects nowhere."""
    fields: dict[str, object] = {
        "mode": mode,
        "connect": (endpoint,) if endpoint else (),
        "listen": ("tcp/127.0.0.1:0",) if mode == "peer" else (),
    }
    fields.update(kw)
    return SessionSettings.model_validate(fields)


@pytest.fixture(name="bus_settings")
def _bus_settings() -> Callable[..., SessionSettings]:
    return bus_settings


@dataclass
class ServiceProcess:
    """A child ``python -m`` process whose stderr JSON lines are collected by a reader thread."""

    name: str
    proc: subprocess.Popen[bytes]
    lines: list[dict[str, object]] = field(default_factory=list)
    raw: list[str] = field(default_factory=list)
    _events: queue.Queue[dict[str, object] | None] = field(default_factory=queue.Queue)
    _reader: threading.Thread | None = None

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in iter(self.proc.stderr.readline, b""):
            text = line.decode(errors="replace").rstrip()
            self.raw.append(text)
            try:
                rec = json.loads(text)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict):
                self.lines.append(rec)
                self._events.put(rec)
        self._events.put(None)

    def wait_log(
        self, msg: str, timeout_s: float = 30.0, *, count: int = 1, **fields: object
    ) -> dict[str, object]:
        """Block until the process has logged ``count`` lines with ``msg`` (and these ``fields``);
        return the last of them. Fails, showing its stderr, on timeout or exit."""

        def matches(rec: dict[str, object]) -> bool:
            return rec.get("msg") == msg and all(rec.get(k) == v for k, v in fields.items())

        deadline = time.monotonic() + timeout_s
        while True:
            found = [rec for rec in list(self.lines) if matches(rec)]
            if len(found) >= count:
                return found[count - 1]
            try:
                item = self._events.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(
                    f"{self.name} did not log {msg!r} {fields or ''} x{count} within {timeout_s} s:\n{self.stderr()}"
                ) from None
            if item is None:
                self._events.put(None)  # keep the end marker for later waits
                found = [rec for rec in list(self.lines) if matches(rec)]
                if len(found) >= count:
                    return found[count - 1]
                raise AssertionError(
                    f"{self.name} exited ({self.proc.poll()}) before logging {msg!r} x{count}:\n{self.stderr()}"
                )

    def stderr(self) -> str:
        return "\n".join(self.raw[-50:])

    def terminate(self, timeout_s: float = 15.0) -> int:
        """SIGTERM and wait; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout_s)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=15)

    def close(self) -> None:
        """Kill if still running, let the reader reach EOF, close the pipe (no ResourceWarning)."""
        self.kill()
        if self._reader is not None:
            self._reader.join(timeout=15)
        if self.proc.stderr is not None:
            self.proc.stderr.close()


def start_process(
    module: str,
    *args: str,
    name: str | None = None,
    env: dict[str, str] | None = None,
    cwd: Path | None = None,
) -> ServiceProcess:
    proc = subprocess.Popen(
        [sys.executable, "-m", module, *args],
        cwd=cwd or REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, **(env or {})},
    )
    sp = ServiceProcess(name or module, proc)
    sp._reader = threading.Thread(target=sp._read, daemon=True, name=f"stderr {sp.name}")
    sp._reader.start()
    return sp


@pytest.fixture
def spawn() -> Iterator[Callable[..., ServiceProcess]]:
    """``spawn(module, *args, wait_alive=True)`` -> ServiceProcess; all stopped at teardown."""
    started: list[ServiceProcess] = []

    def _spawn(
        module: str,
        *args: str,
        wait_alive: bool = True,
        name: str | None = None,
        cwd: Path | None = None,
    ) -> ServiceProcess:
        sp = start_process(module, *args, name=name, cwd=cwd)
        started.append(sp)
        if wait_alive:
            sp.wait_log("alive")
        return sp

    yield _spawn
    for sp in reversed(started):
        with contextlib.suppress(Exception):
            sp.terminate(timeout_s=10)
        with contextlib.suppress(Exception):
            sp.close()


@dataclass
class Router:
    endpoint: str
    port: int
    process: ServiceProcess


@pytest.fixture
def router(spawn: Callable[..., ServiceProcess]) -> Router:
    """A Zenoh router process on a free loopback port, alive before the test starts."""
    p = free_port()
    endpoint = f"tcp/127.0.0.1:{p}"
    sp = spawn("services.runtime.router", "--listen", endpoint, "--id", f"test{p}", name="router")
    return Router(endpoint, p, sp)


PLUGINS_DIR = Path(__file__).resolve().parent / "plugins"


@pytest.fixture
def method_plugins(monkeypatch: pytest.MonkeyPatch) -> Path:
    """Make the test-only Track-Out methods (``tests/plugins/cpt_test_methods``, entry point group
    ``cpt_vtf.methods``) discoverable here (sys.path) and in every process started (PYTHONPATH)."""
    monkeypatch.syspath_prepend(str(PLUGINS_DIR))
    old = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(PLUGINS_DIR) + (os.pathsep + old if old else ""))
    return PLUGINS_DIR
