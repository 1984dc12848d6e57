"""K hosts on one machine: Linux network namespaces on a bridge that lives in a namespace of its own.

Layout of one lab (``prefix`` is unique per lab, so labs of concurrent tests never meet)::

    <prefix>-br      the switch: bridge ``br0``; port ``p<i>`` is host i's cable
    <prefix>-h<i>    host i: loopback up, ``eth0`` = 10.47.0.<i+1>/24, the other end of ``p<i>``

A host's cable is a pair of TAP devices joined by ``deploy.lab.wire``, one process per lab that
copies frames and applies the faults: delay +- jitter and loss in both directions, and a cut
(partition). Every interface is created inside a lab namespace, so the root namespace never gets
one and no packet of the lab can leave the machine.

Needs root, iproute2 (``ip``) and ``/dev/net/tun``; ``unavailable()`` says why a lab cannot be
made here.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

SUBNET = "10.47.0"  # private (RFC 1918), only ever inside the lab's own bridge
REPO = Path(__file__).resolve().parents[2]
_counter = 0


class LabError(RuntimeError):
    """An ``ip`` command or the wire of the lab failed; the message says which and why."""


def unavailable() -> str | None:
    """Why a lab cannot be made here (not root, no iproute2), or None if it can."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    if shutil.which("ip") is None:
        return "`ip` (Debian package iproute2) is not installed"
    if not os.path.exists("/dev/net/tun"):
        return "no /dev/net/tun (TAP devices are the lab's cables)"
    probe = f"cptlab-probe-{os.getpid()}"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if done.returncode != 0:
        return f"cannot create a network namespace: {done.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(*args: str) -> None:
    done = subprocess.run(list(args), capture_output=True, text=True)
    if done.returncode != 0:
        raise LabError(f"{' '.join(args)}: {done.stderr.strip()}")


@dataclass
class Host:
    """One host of the lab: its namespace, address and cable."""

    index: int
    name: str  # A, B, C, ...
    netns: str
    addr: str
    port: str  # its port on the lab's switch
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def endpoint(self, port: int, proto: str = "tcp") -> str:
        return f"{proto}/{self.addr}:{port}"

    def argv(self, *cmd: str) -> list[str]:
        """``cmd`` as run inside this host (``ip netns exec``)."""
        return ["ip", "netns", "exec", self.netns, *cmd]

    def run(self, *cmd: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
        """Run ``cmd`` in this host to completion; its output captured."""
        return subprocess.run(
            self.argv(*cmd), capture_output=True, text=True, timeout=timeout_s, cwd=REPO
        )

    def popen(
        self,
        *cmd: str,
        log: Path | None = None,
        env: dict[str, str] | None = None,
        cwd: Path | None = None,
        stdout: int | None = None,
    ) -> subprocess.Popen[bytes]:
        """Start ``cmd`` in this host (stdout+stderr to ``log``, or ``stdout`` if given);
        the lab stops it at the end."""
        out: object
        if stdout is not None:
            out = stdout
        elif log is not None:
            log.parent.mkdir(parents=True, exist_ok=True)
            out = log.open("ab")
        else:
            out = subprocess.DEVNULL
        proc = subprocess.Popen(
            self.argv(*cmd),
            stdin=subprocess.DEVNULL,
            stdout=out,  # type: ignore[arg-type]
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            cwd=cwd or REPO,
            start_new_session=True,  # its own group: the lab can signal it and its children
        )
        if log is not None and stdout is None:
            out.close()  # type: ignore[union-attr]  # the child holds its own descriptor
        self.procs.append(proc)
        return proc

    def python(self, module: str, *args: str, **kw: object) -> subprocess.Popen[bytes]:
        """``python -m module args`` in this host, with this interpreter (the worktree's code)."""
        return self.popen(sys.executable, "-m", module, *args, **kw)  # type: ignore[arg-type]

    def pids(self) -> list[int]:
        """Every process living in this host's namespace now."""
        done = subprocess.run(["ip", "netns", "pids", self.netns], capture_output=True, text=True)
        return [int(p) for p in done.stdout.split()]


class Lab:
    """``with Lab(4) as lab: a, b = lab.hosts[:2]; a.python(...)``; everything undone at exit."""

    def __init__(self, k: int, *, prefix: str | None = None, seed: int = 0) -> None:
        global _counter
        if not 1 <= k <= 26:
            raise ValueError("a lab has 1 to 26 hosts")
        _counter += 1
        self.prefix = prefix or f"cptlab{os.getpid()}x{_counter}"
        self.switch = f"{self.prefix}-br"
        self.hosts = [
            Host(i, chr(ord("A") + i), f"{self.prefix}-h{i}", f"{SUBNET}.{i + 1}", f"p{i}")
            for i in range(k)
        ]
        self.seed = seed  # of the wire's loss and jitter draws
        self._made: list[str] = []
        self._wire: subprocess.Popen[str] | None = None

    def __enter__(self) -> Lab:
        try:
            self.create()
        except BaseException:
            self.destroy()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.destroy()

    def host(self, name: str) -> Host:
        return next(h for h in self.hosts if h.name == name)

    # -- building ---------------------------------------------------------------------------
    def create(self) -> None:
        _ip("ip", "netns", "add", self.switch)
        self._made.append(self.switch)
        sw = ["ip", "-n", self.switch]
        _ip(*sw, "link", "set", "lo", "up")
        _ip(*sw, "link", "add", "br0", "type", "bridge")
        _ip(*sw, "link", "set", "br0", "up")
        for h in self.hosts:
            _ip("ip", "netns", "add", h.netns)
            self._made.append(h.netns)
            _ip("ip", "-n", h.netns, "link", "set", "lo", "up")
        # The cables: both TAP ends are born inside lab namespaces (deploy.lab.wire).
        cables = [x for h in self.hosts for x in (h.netns, self.switch, h.port)]
        self._wire = subprocess.Popen(
            [sys.executable, "-m", "deploy.lab.wire", "--seed", str(self.seed), *cables],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        assert self._wire.stdout is not None
        if self._wire.stdout.readline().strip() != "ready":
            raise LabError(f"the lab's wire did not start: {self._wire.communicate()[1]}")
        for h in self.hosts:
            _ip(*sw, "link", "set", h.port, "master", "br0")
            _ip(*sw, "link", "set", h.port, "up")
            hn = ["ip", "-n", h.netns]
            _ip(*hn, "addr", "add", f"{h.addr}/24", "dev", "eth0")
            _ip(*hn, "link", "set", "eth0", "up")

    def destroy(self) -> None:
        """Stop every process started in a host (its group: SIGTERM, then SIGKILL), then any
        other process still in a lab namespace, then delete the namespaces."""
        for h in self.hosts:
            for p in h.procs:
                _signal_group(p, signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        for h in self.hosts:
            for p in h.procs:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                _signal_group(p, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=5.0)
        for h in self.hosts:
            if h.netns in self._made:
                for pid in h.pids():  # started in this namespace by a process of ours
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
        if self._wire is not None:
            with contextlib.suppress(Exception):
                self._wire.kill()
                self._wire.communicate(timeout=5.0)
            self._wire = None
        for ns in reversed(self._made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made.clear()

    # -- faults -------------------------------------------------------------------------------
    def _tell(self, **cmd: object) -> None:
        wire = self._wire
        if wire is None or wire.stdin is None or wire.stdout is None:
            raise LabError("the lab is not running")
        wire.stdin.write(json.dumps(cmd) + "\n")
        wire.stdin.flush()
        answer = wire.stdout.readline().strip()
        if answer != "ok":
            raise LabError(f"wire refused {cmd}: {answer or wire.poll()}")

    def shape(
        self, host: Host, *, delay_ms: float = 0.0, jitter_ms: float = 0.0, loss_pct: float = 0.0
    ) -> None:
        """Every frame to or from ``host`` is held ``delay_ms +- jitter_ms`` (normal) and lost
        with probability ``loss_pct`` %, in each direction (so a round trip gains twice)."""
        self._tell(host=host.index, delay_ms=delay_ms, jitter_ms=jitter_ms, loss_pct=loss_pct)

    def unshape(self, host: Host) -> None:
        self.shape(host)

    def cut(self, host: Host) -> None:
        """Partition: the host's cable drops everything; it reaches no other host (its own
        loopback still works, like a machine whose cable was pulled)."""
        self._tell(host=host.index, cut=True)

    def heal(self, host: Host) -> None:
        self._tell(host=host.index, cut=False)

    @contextlib.contextmanager
    def partitioned(self, hosts: Sequence[Host]) -> Iterator[None]:
        for h in hosts:
            self.cut(h)
        try:
            yield
        finally:
            for h in hosts:
                self.heal(h)


def _signal_group(p: subprocess.Popen[bytes], sig: signal.Signals) -> None:
    if p.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, sig)
