"""The viewer process: the bus side and the HTTP side in one TaskGroup, one liveliness token.

``entry_for(http)`` is the ``main`` that ``run_service`` runs, both for ``python -m
services.viewer`` (a child of ``cpt up``) and for ``cpt view`` (in the user's terminal). The
token ``alive/viewer/<id>`` is declared once the page is being served and the subscriptions are
in place, and the log says where (``viewer serving`` with ``url``).
"""

from __future__ import annotations

import argparse
from collections.abc import Awaitable, Callable
from pathlib import Path

from services.runtime import ServiceContext
from services.viewer.address import DEFAULT_HTTP, parse_http, url_of
from services.viewer.guard import Guard
from services.viewer.service import Viewer
from services.viewer.web import bound_port, serve


def add_viewer_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--http",
        default=None,
        metavar="HOST:PORT",
        help=f"where to serve the page (default {DEFAULT_HTTP}; 0.0.0.0:PORT to "
        "let other machines in)",
    )
    p.add_argument(
        "--allow-host",
        action="append",
        default=None,
        metavar="NAME",
        help="a Host name the page answers to besides loopback (repeatable; needs --token-file)",
    )
    p.add_argument(
        "--token-file",
        default=None,
        metavar="FILE",
        help="file holding the token a request by an --allow-host name must carry (?token=)",
    )
    p.add_argument(
        "--vt-poll-s",
        type=float,
        default=2.0,
        help="how often a watched cVTF run's VTs are read from the store (s)",
    )


def guard_of(args: argparse.Namespace) -> Guard:
    """The Host/Origin check of ``--allow-host`` and ``--token-file`` (ValueError if unusable)."""
    token = Path(args.token_file).read_text().strip() if args.token_file else None
    return Guard(frozenset(h.strip().lower() for h in args.allow_host or ()), token or None)


def entry_for(
    http: str,
    vt_poll_s: float = 2.0,
    on_url: Callable[[str], None] | None = None,
    guard: Guard | None = None,
) -> Callable[[ServiceContext], Awaitable[None]]:
    host, port = parse_http(http)

    async def main(ctx: ServiceContext) -> None:
        viewer = Viewer(ctx, vt_poll_s=vt_poll_s)
        runner = await serve(viewer, host, port, guard)
        try:
            url = url_of(host, bound_port(runner))

            def ready() -> None:
                ctx.ready()
                ctx.log.info("viewer serving", extra={"url": url})
                if on_url is not None:
                    on_url(url)

            await viewer.run(ready)
        finally:
            await runner.cleanup()

    return main
