"""The processes of a running deployment, found from /proc by its router's port.

A service started by exec shows ``python -m <module> --id <id> ... --connect <router>`` as its
command line (NUL-separated); one forked by ``cpt up``'s fork server (deploy/forkserver.py)
shows the same line as its title, one string. The fork server itself names no port: it is the
``deploy.forkserver`` child of the deployment's ``cpt up``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple


class Proc(NamedTuple):
    module: str  # what ``python -m`` runs, ``services.`` and ``runtime.`` left out
    pid: int


def argv_of(pid: int | str) -> list[str]:
    """The command line of ``pid`` as words ([] if it is gone)."""
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    parts = raw.rstrip(b"\0").split(b"\0")
    if len(parts) == 1:  # a title set by setproctitle: one string
        parts = parts[0].split()
    return [p.decode(errors="replace") for p in parts]


def process_cpu_s(pid: int | str) -> float:
    """CPU seconds (user + system) of ``pid`` so far (0 if it is gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")


def _parent(pid: str) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1]
    except OSError:
        return None


def deployment_processes(endpoint: str) -> dict[str, Proc]:
    """``module/id`` -> its process, for every process of the deployment at ``endpoint``; its
    supervisor is ``cpt up`` (module ``deploy``) and its fork server ``forkserver``."""
    port = endpoint.rsplit(":", 1)[1]
    out: dict[str, Proc] = {}
    servers: dict[str, str] = {}  # fork servers' pids -> their parents
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        argv = argv_of(pid)
        if "-m" not in argv[:-1]:
            continue
        module = argv[argv.index("-m") + 1]
        if module == "deploy.forkserver":
            servers[pid] = _parent(pid) or ""
            continue
        if not any(port in a for a in argv):
            continue
        module = module.removeprefix("services.").removeprefix("runtime.")
        ident = argv[argv.index("--id") + 1] if "--id" in argv[:-1] else pid
        out["cpt up" if module == "deploy" else f"{module}/{ident}"] = Proc(module, int(pid))
    up = out.get("cpt up")
    for pid, parent in servers.items():
        if up is not None and parent == str(up.pid):
            out["forkserver"] = Proc("deploy.forkserver", int(pid))
    return out
