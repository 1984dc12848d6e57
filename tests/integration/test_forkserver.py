"""``cpt up``'s fork server as real processes: what a forked child is, how its end is reported,
and that nothing outlives the server (deploy/forkserver.py).

The children here run a small module written into the test's directory (on the server's
``PYTHONPATH``), so each property is seen from inside the child: its arguments, environment,
session, parent and output. The services forked by a whole deployment are in
tests/integration/test_deploy_up.py.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from deploy.forkserver import Forked, ForkServer

pytestmark = pytest.mark.integration

FORKEE = """
import os, sys, time
if __name__ == "__main__":
    print("argv", sys.argv[1:], "mark", os.environ.get("MARK"), flush=True)
    print("own session", os.getsid(0) == os.getpid(), "parent", os.getppid(), flush=True)
    print("stdin", os.read(0, 10) == b"", flush=True)
    what = sys.argv[1]
    if what == "exit":
        sys.exit(int(sys.argv[2]))
    if what == "raise":
        raise RuntimeError("boom in the child")
    if what == "sleep":
        time.sleep(120)
"""


@pytest.fixture
def forkee(tmp_path: Path) -> dict[str, str]:
    """The server's environment: the module ``forkee`` importable, ``MARK`` unset."""
    (tmp_path / "forkee.py").write_text(FORKEE)
    env = {k: v for k, v in os.environ.items() if k != "MARK"}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), *sys.path])
    return env


async def _output(child: Forked) -> str:
    assert child.stdout is not None
    async with asyncio.timeout(30):
        return (await child.stdout.read()).decode()


async def _server(env: dict[str, str], tmp_path: Path, *modules: str) -> ForkServer:
    return await ForkServer.start(list(modules), env, tmp_path / "forkserver.log")


async def _spawn(server: ForkServer, argv: list[str], env: dict[str, str]) -> Forked:
    child = await server.spawn(argv, env)
    assert child is not None
    return child


async def test_a_forked_child_is_the_command_it_stands_for(
    forkee: dict[str, str], tmp_path: Path
) -> None:
    server = await _server(forkee, tmp_path, "no_such_module_here", "forkee")
    try:
        # A module that does not import is refused: its children are started by exec. The
        # modules after it are still imported.
        assert await server.spawn(["no_such_module_here"], forkee) is None
        assert "No module named 'no_such_module_here'" in (tmp_path / "forkserver.log").read_text()
        assert not server.holds("a_module_it_was_not_given")

        child = await _spawn(server, ["forkee", "exit", "3"], {**forkee, "MARK": "m1"})
        out = await _output(child)
        async with asyncio.timeout(30):
            assert await child.wait() == 3
        assert child.returncode == 3
        assert "argv ['exit', '3'] mark m1" in out  # its own arguments and environment
        assert f"own session True parent {server.proc.pid}" in out  # the lifeline's parent
        assert "stdin True" in out  # /dev/null

        failing = await _spawn(server, ["forkee", "raise"], forkee)
        out = await _output(failing)
        async with asyncio.timeout(30):
            assert await failing.wait() == 1
        assert "RuntimeError: boom in the child" in out
        assert "mark None" in out
    finally:
        await server.close()
    async with asyncio.timeout(10):
        assert await server.proc.wait() == 0


async def test_a_signal_ends_a_child_and_its_title_names_it(
    forkee: dict[str, str], tmp_path: Path
) -> None:
    server = await _server(forkee, tmp_path, "forkee")
    try:
        child = await _spawn(server, ["forkee", "sleep"], forkee)
        assert child.stdout is not None
        async with asyncio.timeout(30):
            await child.stdout.readline()  # it runs
        cmdline = _cmdline(child.pid)
        assert f"{sys.executable} -m forkee sleep" in cmdline
        child.send_signal(signal.SIGTERM)
        async with asyncio.timeout(30):
            assert await child.wait() == -signal.SIGTERM
        with pytest.raises(ProcessLookupError):  # never a later process that took its pid
            child.send_signal(signal.SIGTERM)
    finally:
        await server.close()


async def test_children_do_not_outlive_their_fork_server(
    forkee: dict[str, str], tmp_path: Path
) -> None:
    server = await _server(forkee, tmp_path, "forkee")
    child = await _spawn(server, ["forkee", "sleep"], forkee)
    assert child.stdout is not None
    async with asyncio.timeout(30):
        await child.stdout.readline()
    server.proc.kill()  # as when its supervisor is SIGKILLed: the kernel ends it
    async with asyncio.timeout(30):
        await child.wait()  # said to whoever waits, though nobody reaped it for us
    await asyncio.to_thread(_until_gone, child.pid)  # its lifeline's SIGTERM
    assert not server.holds("forkee")  # later starts go by exec
    assert await server.spawn(["forkee", "sleep"], forkee) is None
    await server.close()


def _cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().decode()


def _until_gone(pid: int, timeout_s: float = 30.0) -> None:
    """Until ``pid`` has exited (gone, or a zombie its new parent has not reaped yet)."""
    deadline = time.monotonic() + timeout_s
    while Path(f"/proc/{pid}").exists() and _state(pid) != "Z":
        assert time.monotonic() < deadline, f"{pid} still runs"
        time.sleep(0.05)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


async def test_no_child_is_forked_once_an_import_has_started_a_thread(
    forkee: dict[str, str], tmp_path: Path
) -> None:
    (tmp_path / "threader.py").write_text(
        "import threading, time\nthreading.Thread(target=time.sleep, args=(60,), daemon=True).start()\n"
    )
    server = await _server(forkee, tmp_path, "forkee", "threader")
    try:
        # forkee imported fine, but the check is made at each fork: refused once a thread runs.
        assert await server.spawn(["threader"], forkee) is None
        assert await server.spawn(["forkee", "exit", "0"], forkee) is None
    finally:
        await server.close()
