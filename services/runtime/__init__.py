"""The only package that imports zenoh: session settings, the asyncio bus adapter, the service runner.

Public surface (see docs/runtime.md)::

    settings = settings_from_args(args)            # after add_session_args(parser)
    run_service("world_sim", args.id, main, settings, shutdown_s=5.0)

    async def main(ctx: ServiceContext) -> None:    # ctx.bus, ctx.keys, ctx.log, ctx.tg
        async with ctx.bus.subscribe(key, policy="drop_oldest", maxsize=64) as sub:
            async for sample in sub: ...            # sample.key, sample.payload (bytes)
        await ctx.bus.publish(key, message)         # bytes or a protocol Message
        replies = await ctx.bus.query(key, payload=msg, timeout_s=2.0, target="all")
        async with ctx.bus.queryable(key, handler): ...
        async with ctx.bus.membership() as view: view.alive; view.events()

The router runs as ``python -m services.runtime.router`` (not imported here).
"""

from services.runtime.bridge import Bridge, Policy
from services.runtime.bus import (
    Bus,
    Handler,
    IncomingQuery,
    Payload,
    Publisher,
    Reply,
    Sample,
    Subscription,
    Token,
    zenoh_config,
)
from services.runtime.logs import configure_logging
from services.runtime.membership import EventStream, Membership, MembershipEvent, membership
from services.runtime.service import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SHUTDOWN_OVERRUN,
    Main,
    ServiceContext,
    exit_process,
    run_service,
)
from services.runtime.settings import (
    DEFAULT_ROUTER_ENDPOINT,
    AuthSettings,
    Mode,
    SessionSettings,
    TlsSettings,
    add_session_args,
    settings_from_args,
)

__all__ = [
    "DEFAULT_ROUTER_ENDPOINT",
    "EXIT_FAILED",
    "EXIT_OK",
    "EXIT_SHUTDOWN_OVERRUN",
    "AuthSettings",
    "Bridge",
    "Bus",
    "EventStream",
    "Handler",
    "IncomingQuery",
    "Main",
    "Membership",
    "MembershipEvent",
    "Mode",
    "Payload",
    "Policy",
    "Publisher",
    "Reply",
    "Sample",
    "ServiceContext",
    "SessionSettings",
    "Subscription",
    "TlsSettings",
    "Token",
    "add_session_args",
    "configure_logging",
    "exit_process",
    "membership",
    "run_service",
    "settings_from_args",
    "zenoh_config",
]
