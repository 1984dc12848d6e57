"""The issue-12 placement on a lab of four hosts, started with ``cpt up`` as an operator would.

    A  router (listening on every address), tracker, world simulator, replica vt0
    B  robots 0-1                 (cpt up --only robot_agent --connect tcp/<A>:7447 --robots 0-1)
    C  robots 2-3
    D  replicas vt1, vt2          (a deployment file of its own: ids other than A's)

With ``routers=2`` host A runs a second router (on port 7448, linked to the first), and every
other host's services connect to both (Zenoh clients fail over between their endpoints).

``start_secured(lab, workdir)`` is the same placement (one router) secured as docs/deploy.md
section 3 says: ``cpt security init`` with the four hosts and the fleet layout (one identity per
robot-agent process: ``agent-robots0-1`` on B, ``agent-robots2-3`` on C), TLS with mutual
authentication on ``tls/<A>:7447``, a user per service and the router's access control; each
host's file is ``deployment_toml`` of its own services, so each runs as its own role.

``start(lab, workdir)`` writes the deployment files under ``workdir``, starts one ``cpt up`` per
host and waits for each to print ``ready``; the ``Placement`` it returns knows every supervisor,
so a test or benchmark can kill, cut and heal what it likes. The lab stops everything at exit.
"""

from __future__ import annotations

import subprocess
import threading
from dataclasses import dataclass, field
from pathlib import Path

from deploy.deployment import load
from deploy.lab.hosts import Host, Lab
from deploy.security.init import deployment_toml, init, parse_hosts
from deploy.security.policy import Fleet

PORT = 7447
FLEET: Fleet = {"robots0-1": (0, 1), "robots2-3": (2, 3)}  # B's agent process, C's
LEASE_MS = 6000  # link lease: a cut host's tokens vanish within about this (and its robots drop);
# 2 s (and 4 s) proved too tight on a loaded 2-core machine: a live host's keep-alives were missed


def _toml(
    router: str, services: dict[str, dict[str, object]], lease_ms: int, mode: str = "peer"
) -> str:
    def val(v: object) -> str:
        if isinstance(v, list):
            return "[" + ", ".join(f'"{x}"' for x in v) + "]"
        return f'"{v}"'

    lines = [
        "[deployment]",
        f'router = "{router}"',
        f'mode = "{mode}"',
        f"lease_ms = {lease_ms}",
        "",
    ]
    for name, spec in services.items():
        lines.append(f"[services.{name}]")
        lines += [f"{k} = {val(v)}" for k, v in spec.items()]
        lines.append("")
    return "\n".join(lines)


def host_files(lab: Lab, workdir: Path, routers: int = 1) -> dict[str, Path]:
    """One deployment file per host of the placement."""
    a = lab.hosts[0]
    routes = [a.endpoint(PORT + i) for i in range(routers)]
    agent: dict[str, object] = {"module": "services.robot_agent"}
    # A client whose router restarts (one router, restarted by cpt up in about 3 s) or fails
    # over (two routers) loses its tokens for a moment: the world keeps a robot whose token
    # vanished, and an agent its simulator, for 5 s, so the run goes on once they are back.
    grace = ["--sim-grace-s", "5"]
    store = {"module": "services.vt_store", "args": ["--data", str(workdir / "vt-{id}.sqlite")]}
    a_services: dict[str, dict[str, object]] = {
        "router": {"module": "services.runtime.router", "ids": ["0"]}
    }
    if routers == 2:
        # The second router on A links to the first: one routed system with two doors.
        # (It gets the services' session flags, so --mode router last; --connect appends.)
        a_services["router2"] = {
            "module": "services.runtime.router", "ids": ["1"], "alive_as": "router",
            "args": ["--mode", "router", "--listen", f"tcp/0.0.0.0:{PORT + 1}"],
        }  # fmt: skip
    # A's own services join every router of A (--connect appends to the session's endpoint).
    both = [a for i in range(1, routers) for a in ("--connect", f"tcp/127.0.0.1:{PORT + i}")]
    a_services |= {
        "vt_store": {**store, "ids": ["vt0"], "args": [*store["args"], *both]},  # type: ignore[list-item]
        "tracker": {"module": "services.tracker", "ids": ["0"],
                    "args": ["--db", str(workdir / "tracker.sqlite"), "--grace-s", "10", *both]},
        "world_sim": {"module": "services.world_sim", "ids": ["sim0"],
                      "args": [*both, "--drop-grace-s", "5"]},
    }  # fmt: skip
    files = {
        # Two routers: A's services are clients too (each on one router, failing over to the
        # other), since peers joined to both routers did not see the second router's token.
        "A": _toml(f"tcp/127.0.0.1:{PORT}", a_services, LEASE_MS, "client" if routers > 1 else "peer"),
        "B": _toml(routes[0], {"robot_agent": {**agent, "ids": ["robots0-1"],
                               "args": ["--robots", "0-1", *grace]}}, LEASE_MS),
        "C": _toml(routes[0], {"robot_agent": {**agent, "ids": ["robots2-3"],
                               "args": ["--robots", "2-3", *grace]}}, LEASE_MS),
        "D": _toml(routes[0], {"vt_store": {**store, "ids": ["vt1", "vt2"]}}, LEASE_MS),
    }  # fmt: skip
    workdir.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, text in files.items():
        out[name] = workdir / f"{name}.toml"
        out[name].write_text(text)
    return out


@dataclass
class Supervised:
    """One host's ``cpt up``: its process and the lines it printed."""

    host: Host
    proc: subprocess.Popen[bytes]
    lines: list[str] = field(default_factory=list)
    _cond: threading.Condition = field(default_factory=threading.Condition)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in iter(self.proc.stdout.readline, b""):
            with self._cond:
                self.lines.append(raw.decode(errors="replace").rstrip())
                self._cond.notify_all()
        self.proc.stdout.close()
        with self._cond:
            self.lines.append("<exited>")
            self._cond.notify_all()

    def wait(self, text: str, timeout_s: float = 120.0, count: int = 1) -> str:
        def hits() -> list[str]:
            return [ln for ln in self.lines if text in ln]

        with self._cond:
            self._cond.wait_for(
                lambda: len(hits()) >= count or "<exited>" in self.lines, timeout=timeout_s
            )
            found = hits()
        if len(found) < count:
            tail = "\n".join(self.lines[-20:])
            raise TimeoutError(f"cpt up on {self.host.name}: no {text!r} x{count}:\n{tail}")
        return found[count - 1]


@dataclass
class Placement:
    lab: Lab
    workdir: Path
    up: dict[str, Supervised]
    routers: list[str]  # endpoints an outside session connects to
    security: Path | None = None  # a secured placement's ``cpt security init`` directory

    def as_role(self, role: str, host: str = "A") -> list[str]:
        """Session flags of a secured placement: ``role``'s credentials, ``host``'s certificate."""
        if self.security is None:
            return []
        return ["--security", str(self.security), "--role", role, "--host", host]

    def connect_args(self) -> list[str]:
        """For session flags (services.runtime): every router endpoint (secured: as observer)."""
        return ["--connect", ",".join(self.routers), *self.as_role("observer")]

    def operator_args(self) -> list[str]:
        """For the experiment commands (one endpoint): the last router, the one the two-router
        scenario keeps (secured: as operator)."""
        return ["--connect", self.routers[-1], *self.as_role("operator")]


def start_host(lab: Lab, name: str, file: Path, workdir: Path, extra: list[str]) -> Supervised:
    host = lab.host(name)
    proc = host.python(
        "deploy", "up", "-f", str(file), "--log-dir", str(workdir / f"logs-{name}"),
        "--id", f"deploy-{name}", *extra, stdout=subprocess.PIPE, cwd=workdir,
    )  # fmt: skip
    sup = Supervised(host, proc)
    threading.Thread(target=sup._read, daemon=True, name=f"cpt up {name}").start()
    return sup


def start(lab: Lab, workdir: Path, routers: int = 1) -> Placement:
    """Start the placement; returns once every host's ``cpt up`` printed ``ready``."""
    files = host_files(lab, workdir, routers)
    a = lab.hosts[0]
    listen = [f"tcp/0.0.0.0:{PORT}"]
    up = {"A": start_host(lab, "A", files["A"], workdir, ["--router-listen", listen[0]])}
    up["A"].wait("ready:")
    endpoints = [a.endpoint(PORT + i) for i in range(routers)]
    for name in ("B", "C", "D"):
        # Clients with every router endpoint: Zenoh fails over between them.
        up[name] = start_host(lab, name, files[name], workdir, ["--connect", ",".join(endpoints)])
    for name in ("B", "C", "D"):
        up[name].wait("ready:")
    return Placement(lab, workdir, up, endpoints)


def secured_files(lab: Lab, workdir: Path, fleet: Fleet = FLEET) -> tuple[Path, dict[str, Path]]:
    """``cpt security init`` of the placement (its directory) and one secured deployment file per
    host in it (paths in ``[security]`` are relative to the file)."""
    plain = host_files(lab, workdir / "plain", routers=1)
    a = lab.hosts[0]
    sec = workdir / "secure"
    sec.mkdir(parents=True, exist_ok=True)
    router = a.endpoint(PORT, "tls")
    init(sec, parse_hosts([f"{h.name}={h.addr}" for h in lab.hosts]), router=router,
         deployment=plain["A"], fleet=fleet)  # fmt: skip
    owned = {"B": "robots0-1", "C": "robots2-3"}  # the agent process each robot host runs
    files = {}
    for name, path in plain.items():
        part = {owned[name]: fleet[owned[name]]} if name in owned else fleet
        files[name] = sec / f"{name}.toml"
        files[name].write_text(deployment_toml(load(path), router, "cpt", name, part))
        load(files[name])  # what we wrote must load
    return sec, files


def start_secured(lab: Lab, workdir: Path, fleet: Fleet = FLEET) -> Placement:
    """The secured placement; returns once every host's ``cpt up`` printed ``ready``."""
    sec, files = secured_files(lab, workdir, fleet)
    a = lab.hosts[0]
    router = a.endpoint(PORT, "tls")
    up = {"A": start_host(lab, "A", files["A"], workdir,
                          ["--router-listen", f"tls/0.0.0.0:{PORT}", "--host", "A",
                           "--viewer-http", "off"])}  # fmt: skip
    up["A"].wait("ready:")
    for name in ("B", "C", "D"):
        up[name] = start_host(
            lab, name, files[name], workdir, ["--connect", router, "--host", name]
        )
    for name in ("B", "C", "D"):
        up[name].wait("ready:")
    return Placement(lab, workdir, up, [router], security=sec)
