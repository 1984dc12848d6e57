"""A Zenoh router in a Python process: ``python -m services.runtime.router [--listen ENDPOINT]``.

Zenoh routes in Rust inside the session, so a Python process in ``router`` mode is a full router
(no plugins: no storage manager, no REST, notes 1.1). It listens on ``tcp/127.0.0.1:7447`` unless
told otherwise, connects to other routers given with ``--connect`` (multi-machine), and holds the
liveliness token ``<root>/v1/alive/router/<id>`` like every service.
"""

from __future__ import annotations

import argparse
import asyncio

from services.runtime.service import ServiceContext, exit_process, run_service
from services.runtime.settings import (
    DEFAULT_ROUTER_ENDPOINT,
    SessionSettings,
    add_session_args,
    settings_from_args,
)

# scouting/delay 0: zenoh.open otherwise waits 0.5 s for discoveries a router does not need (it
# is the hub: whoever connects later declares itself then); that was 0.5 s of every `cpt up`.
ROUTER_DEFAULTS = SessionSettings(
    mode="router",
    listen=(DEFAULT_ROUTER_ENDPOINT,),
    connect=(),
    extra={"scouting/delay": 0},
)


def router_settings(args: argparse.Namespace) -> SessionSettings:
    return settings_from_args(args, base=ROUTER_DEFAULTS)


async def serve(ctx: ServiceContext) -> None:
    ctx.log.info(
        "routing",
        extra={"listen": list(ctx.settings.listen), "connect": list(ctx.settings.connect)},
    )
    await asyncio.Event().wait()  # routing happens inside zenoh; run until stopped


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.runtime.router", description=__doc__)
    add_session_args(parser, default_id="0")
    parser.add_argument("--shutdown-s", type=float, default=5.0, help="bound on a graceful stop, s")
    args = parser.parse_args(argv)
    settings = router_settings(args)
    if settings.mode != "router":
        parser.error("a router runs in mode router")
    return run_service(
        "router", args.id, serve, settings, shutdown_s=args.shutdown_s, log_level=args.log_level
    )


if __name__ == "__main__":
    exit_process(main())
