"""``cpt up``: start a deployment (default: everything on this machine) and keep it running.

    cpt up                                   # the default one-machine deployment
    cpt up --router tcp/127.0.0.1:7500       # the same on another port
    cpt up --only robot_agent --connect tcp/10.0.0.5:7447 --robots 4-7   # join another machine

Ctrl-C (or SIGTERM) stops every child and exits 0.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import sys
from pathlib import Path

from deploy.deployment import (
    DEFAULT_FILE,
    ROUTER,
    Deployment,
    DeploymentError,
    load,
    override,
)
from deploy.supervisor import (
    KILL_MARGIN_S,
    Child,
    DeployFailed,
    Supervisor,
    early_fork_server,
    table,
)
from services.runtime import (
    ServiceContext,
    SessionSettings,
    add_session_args,
    run_service,
    settings_from_args,
)
from services.runtime.reachability import listening
from services.viewer.address import http_of_args, parse_http, url_of

FAST_RETRY = '{"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 1.5}'


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "up",
        help="start a deployment and keep it running",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--deployment",
        "-f",
        default=None,
        metavar="FILE",
        help=f"deployment TOML (default {DEFAULT_FILE})",
    )
    p.add_argument(
        "--only",
        action="append",
        default=None,
        metavar="SERVICE",
        help="start only these services (repeatable, comma list)",
    )
    p.add_argument(
        "--connect",
        default=None,
        metavar="ENDPOINT",
        help="join the router at ENDPOINT instead of starting one (services run as clients)",
    )
    p.add_argument(
        "--router",
        default=None,
        metavar="ENDPOINT",
        help="the router endpoint to start and use (default from the file, tcp/127.0.0.1:7447)",
    )
    p.add_argument(
        "--router-listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="what the router listens on, e.g. tcp/0.0.0.0:7447 to accept other machines (repeatable)",
    )
    p.add_argument("--root", default=None, help="key root (default from the file, cpt)")
    p.add_argument(
        "--mode", choices=["peer", "client"], default=None, help="session mode of the services"
    )
    p.add_argument(
        "--robots",
        default=None,
        metavar="IDS",
        help="robot ids the robot_agent hosts, e.g. 0-3 or 4-7 or 0,2",
    )
    p.add_argument(
        "--count",
        action="append",
        default=None,
        metavar="SERVICE=N",
        help="run N instances of SERVICE (e.g. vt_store=3)",
    )
    p.add_argument(
        "--host",
        default=None,
        metavar="NAME",
        help="secured deployments: use this machine's certificate (certs/NAME.pem of the file)",
    )
    p.add_argument(
        "--log-dir", default=".cpt/logs", help="where each child's log goes (default .cpt/logs)"
    )
    p.add_argument(
        "--id", default=None, help="this supervisor's instance id (default deploy-<host>)"
    )
    p.add_argument(
        "--viewer-http",
        default=None,
        metavar="HOST:PORT",
        help="where the viewer serves its page (default from the file, 127.0.0.1:7480; "
        "port 0: a free one; off: no viewer)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the command lines and exit")
    p.add_argument("--log-level", default="INFO")
    p.set_defaults(func=run)


def build(args: argparse.Namespace) -> Deployment:
    only = [s.strip() for v in args.only or [] for s in v.split(",") if s.strip()] or None
    counts: dict[str, int] = {}
    for item in args.count or []:
        name, sep, n = item.partition("=")
        if not sep or not n.isdigit():
            raise DeploymentError(f"--count expects SERVICE=N, got {item!r}")
        counts[name] = int(n)
    return override(
        load(args.deployment),
        only=only,
        router=args.router,
        router_listen=args.router_listen,
        connect=args.connect,
        root=args.root,
        mode=args.mode,
        robots=args.robots,
        counts=counts,
        host=args.host,
        viewer_http=args.viewer_http,
    )


def supervisor_settings(d: Deployment) -> SessionSettings:
    """The supervisor's own session: it sees what its children see. Always a peer, because a
    client cannot open before its router exists (the supervisor starts the router); it listens
    only when the children are peers (client children reach it through the router)."""
    bus = d.deployment
    argv = [
        "--mode",
        "peer",
        "--connect",
        bus.router,
        "--root",
        bus.root,
        *d.security.flags(router=False),
        *d.security.role_flags("supervisor"),
    ]
    argv += ["--listen", "tcp/127.0.0.1:0" if d.mode == "peer" else "none"]
    if ROUTER in d.services:
        # It opens before the router it starts exists: without these, zenoh.open waits 0.5 s
        # (scouting delay) and the first retry of the connect comes 1 s later, doubling; the
        # children waited for the supervisor to see the router's token for 1-2 s. Retrying
        # every 50 ms (at most 0.5 s apart) it is linked about as soon as the router listens.
        argv += ["--zenoh", "scouting/delay=0", "--zenoh", f"connect/retry={FAST_RETRY}"]
    p = argparse.ArgumentParser()
    add_session_args(p)
    return settings_from_args(p.parse_args(argv))


def private_files(log_dir: Path) -> None:
    """A secured deployment keeps what it writes to its own user: files 0600 in folders 0700.

    The umask is inherited by every child, so the SQLite files of the store and the tracker (and
    SQLite's -wal/-shm beside them, which take the database's mode), the logs and every folder a
    child creates get it; the log folder and the logs already there are tightened too."""
    os.umask(0o077)
    log_dir.mkdir(parents=True, exist_ok=True)
    log_dir.chmod(0o700)
    for f in log_dir.iterdir():
        if f.is_file():
            f.chmod(0o600)


def viewer_url(d: Deployment) -> str | None:
    """The URL of the deployment's viewer page (None: no viewer, or it picks a free port)."""
    spec = d.services.get("viewer")
    if spec is None:
        return None
    host, port = parse_http(http_of_args(spec.args))
    return url_of(host, port) if port else None


def _say(text: str) -> None:
    print(text, flush=True)


def run(args: argparse.Namespace) -> int:
    try:
        d = build(args)
    except DeploymentError as exc:
        print(f"cpt up: {exc}", file=sys.stderr)
        return 2
    if not d.services:
        print(
            "cpt up: nothing to start (empty deployment or --only matched nothing)", file=sys.stderr
        )
        return 2
    if args.dry_run:
        for inst in d.instances():
            print(f"{inst.label}: python -m {' '.join(inst.argv(d))}")
        return 0
    if ROUTER in d.services:
        taken = [e for e in d.deployment.router_listen or [d.deployment.router] if listening(e)]
        if taken:
            print(
                f"cpt up: {', '.join(taken)} is already in use: another deployment (or the "
                "orphans of a `cpt up` that was killed) runs there; `cpt status` lists what is "
                "alive. Stop it first, or use --router ENDPOINT for another port.",
                file=sys.stderr,
            )
            return 1
    log_dir = Path(args.log_dir).resolve()
    if d.security.authenticates:
        private_files(log_dir)
    sup_id = args.id or "deploy-" + re.sub(r"[^A-Za-z0-9_-]", "-", socket.gethostname())[:50]

    # Before the session opens (its runtime's threads): the services' imports start now.
    early = early_fork_server(d, log_dir)

    async def main(ctx: ServiceContext) -> None:
        sup = Supervisor(d, ctx, log_dir, _say, early)
        n = len(sup.children)
        _say(
            f"cpt up: starting {n} processes on {d.deployment.router} (root {d.deployment.root}); logs in {log_dir}"
        )

        def ready(children: list[Child]) -> None:
            _say(table(children, d))
            url = viewer_url(d)
            if url is not None:
                _say(f"viewer: {url}")
            _say(f"ready: {n} processes alive on {d.deployment.router} (Ctrl-C stops them all)")
            ctx.log.info("ready", extra={"processes": n, "router": d.deployment.router})

        try:
            await sup.run(ready)
        except DeployFailed as exc:
            _say(f"cpt up: {exc}")
            raise

    bound = max(s.shutdown_s for s in d.services.values()) * 2 + 2 * KILL_MARGIN_S
    return run_service(
        "deploy", sup_id, main, supervisor_settings(d), shutdown_s=bound, log_level=args.log_level
    )
