"""Fixtures of the host lab (``deploy.lab``): hosts as network namespaces. Where they cannot be
made (not root, no iproute2 or /dev/net/tun) every test here is skipped, saying why, except under
CI (``CI`` set), where that fails them: CI runs as root and must run them.

- ``lab_factory(k)``: a ``Lab`` of k hosts, destroyed at teardown (its processes stopped first),
  even if the test fails.
- ``wait_line(proc, text, timeout_s)``: read a process's stdout until a line contains ``text``.
"""

from __future__ import annotations

import contextlib
import subprocess
import threading
from collections.abc import Callable, Iterator

import pytest
from conftest import missing

from deploy.lab import Lab, unavailable


@pytest.fixture(scope="session", autouse=True)
def _lab_available() -> None:
    # Session scope: set up before the modules' lab fixtures (a placement makes its lab).
    why = unavailable()
    if why is not None:
        missing(f"host lab: {why}")


@pytest.fixture
def lab_factory() -> Iterator[Callable[..., Lab]]:
    labs: list[Lab] = []

    def make(k: int, **kw: object) -> Lab:
        lab = Lab(k, **kw)  # type: ignore[arg-type]
        lab.create()
        labs.append(lab)
        return lab

    try:
        yield make
    finally:
        for lab in labs:
            with contextlib.suppress(Exception):
                lab.destroy()


class Lines:
    """The stdout lines of a process, read by a thread; ``wait(text)`` blocks until one holds it."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._done = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in iter(self.proc.stdout.readline, b""):
            with self._cond:
                self.lines.append(raw.decode(errors="replace").rstrip())
                self._cond.notify_all()
        self.proc.stdout.close()  # end of file: the process is gone (no ResourceWarning)
        with self._cond:
            self._done = True
            self._cond.notify_all()

    def wait(self, text: str, timeout_s: float = 60.0) -> str:
        def found() -> str | None:
            return next((ln for ln in self.lines if text in ln), None)

        with self._cond:
            ok = self._cond.wait_for(lambda: found() is not None or self._done, timeout_s)
            hit = found()
        if hit is None:
            tail = "\n".join(self.lines[-30:])
            state = "exited" if self._done else f"not within {timeout_s} s"
            raise AssertionError(f"no line with {text!r} ({state}, ok={ok}):\n{tail}")
        return hit
