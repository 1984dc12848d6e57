"""The lab's cables: a user-space link between each host and the switch, with delay, loss and cuts.

Each host's ``eth0`` is a TAP device inside the host's namespace, and its switch port ``p<i>`` a
TAP device inside the switch namespace (a port of ``br0``). This process copies Ethernet frames
between the two ends of every cable and is where the faults happen: a frame in either direction
is held ``delay +- jitter`` ms (normal, never negative) and dropped with probability ``loss`` %;
a cut cable drops everything. Frames of one direction keep their order (a jittered frame never
overtakes an earlier one, like ``netem`` with a FIFO child), so TCP sees delay and loss but no
reordering. We need it because the kernels we run on may lack ``sch_netem``.

Both TAPs of a cable are created while this process sits in the namespace they belong to
(``setns``), so no interface ever exists in the root namespace. When the process ends its TAPs
vanish with it.

Control, one JSON object per stdin line, each answered with a line ``ok`` (or ``error: ...``):
``{"host": 1, "delay_ms": 20, "jitter_ms": 5, "loss_pct": 1}``, ``{"host": 1, "cut": true}``.

    python -m deploy.lab.wire --seed 1 NS_HOST0 NS_SWITCH PORT0 [NS_HOST1 NS_SWITCH PORT1 ...]
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import fcntl
import heapq
import json
import os
import random
import selectors
import struct
import sys
import time
from dataclasses import dataclass

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000
CLONE_NEWNET = 0x40000000
FRAME_MAX = 65_536


def _enter(netns: str) -> None:
    """Move this (single-threaded) process into the named network namespace."""
    libc = ctypes.CDLL(None, use_errno=True)
    fd = os.open(f"/run/netns/{netns}", os.O_RDONLY)
    try:
        if libc.setns(fd, CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"setns {netns}: {os.strerror(err)}")
    finally:
        os.close(fd)


def open_tap(netns: str, name: str) -> int:
    """A TAP device ``name`` created inside ``netns``; returns its non-blocking descriptor."""
    _enter(netns)
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH22x", name.encode(), IFF_TAP | IFF_NO_PI))
    return fd


@dataclass
class Shape:
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss_pct: float = 0.0
    cut: bool = False


class Wire:
    """Every cable of a lab; ``pump`` forever."""

    def __init__(self, ends: list[tuple[int, int]], seed: int) -> None:
        self.ends = ends  # per host: (host-side fd, switch-side fd)
        self.shapes = [Shape() for _ in ends]
        self.rng = random.Random(seed)
        self.queue: list[tuple[float, int, int, bytes]] = []  # (due, seq, out fd, frame)
        self.last_due: dict[int, float] = {}
        self.seq = 0
        self.sel = selectors.DefaultSelector()
        for i, (h, s) in enumerate(ends):
            self.sel.register(h, selectors.EVENT_READ, (i, s))  # host -> switch
            self.sel.register(s, selectors.EVENT_READ, (i, h))  # switch -> host
        self.sel.register(sys.stdin.fileno(), selectors.EVENT_READ, None)
        os.set_blocking(sys.stdin.fileno(), True)
        self._stdin = b""

    def _control(self) -> bool:
        chunk = os.read(sys.stdin.fileno(), 4096)
        if not chunk:
            return False  # the lab closed our stdin: stop
        self._stdin += chunk
        while b"\n" in self._stdin:
            line, self._stdin = self._stdin.split(b"\n", 1)
            try:
                cmd = json.loads(line)
                shape = self.shapes[int(cmd.pop("host"))]
                for k, v in cmd.items():
                    if not hasattr(shape, k):
                        raise ValueError(f"unknown setting {k}")
                    setattr(shape, k, type(getattr(shape, k))(v))
                reply = "ok"
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                reply = f"error: {exc}"
            sys.stdout.write(reply + "\n")
            sys.stdout.flush()
        return True

    def _forward(self, host: int, src: int, dst: int, now: float) -> None:
        for _ in range(64):  # drain what is there, bounded so one side cannot starve another
            try:
                frame = os.read(src, FRAME_MAX)
            except BlockingIOError:
                return
            shape = self.shapes[host]
            if shape.cut or (shape.loss_pct > 0 and self.rng.random() * 100.0 < shape.loss_pct):
                continue
            hold_s = 0.0
            if shape.delay_ms > 0 or shape.jitter_ms > 0:
                hold_s = max(0.0, self.rng.gauss(shape.delay_ms, shape.jitter_ms)) / 1000.0
            due = max(now + hold_s, self.last_due.get(dst, 0.0))  # FIFO per direction
            self.last_due[dst] = due
            if due <= now:
                self._write(dst, frame)
            else:
                self.seq += 1
                heapq.heappush(self.queue, (due, self.seq, dst, frame))

    @staticmethod
    def _write(fd: int, frame: bytes) -> None:
        with contextlib.suppress(OSError):  # a full or downed TAP drops it, as a real link would
            os.write(fd, frame)

    def pump(self) -> None:
        while True:
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                _, _, fd, frame = heapq.heappop(self.queue)
                self._write(fd, frame)
            timeout = max(0.0, self.queue[0][0] - now) if self.queue else None
            for key, _ in self.sel.select(timeout):
                if key.data is None:
                    if not self._control():
                        return
                    continue
                host, dst = key.data
                self._forward(host, int(key.fd), dst, time.monotonic())  # type: ignore[arg-type]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.lab.wire", description=__doc__)
    p.add_argument("--seed", type=int, default=0, help="seed of the loss and jitter draws")
    p.add_argument("cables", nargs="+", metavar="NS_HOST NS_SWITCH PORT")
    args = p.parse_args(argv)
    if len(args.cables) % 3:
        p.error("cables come in triples: host namespace, switch namespace, port name")
    triples = [args.cables[i : i + 3] for i in range(0, len(args.cables), 3)]
    ends = [(open_tap(h, "eth0"), open_tap(sw, port)) for h, sw, port in triples]
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    Wire(ends, args.seed).pump()
    return 0


if __name__ == "__main__":
    sys.exit(main())
