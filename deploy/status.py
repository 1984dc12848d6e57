"""``cpt status``: every live service on the bus, from their liveliness tokens.

Any Zenoh client can do the same: a liveliness ``get`` on ``<root>/v1/alive/**``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from collections import defaultdict

from protocol import ProtocolError
from services.runtime import Bus, SessionSettings, add_session_args, settings_from_args

STATUS_DEFAULTS = SessionSettings(mode="client", listen=())


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "status", help="list every live service on the bus", description=__doc__
    )
    add_session_args(p, default_id="status")
    p.add_argument("--timeout-s", type=float, default=2.0, help="how long to wait for answers")
    p.set_defaults(func=run)


async def live_services(settings: SessionSettings, timeout_s: float) -> dict[str, list[str]]:
    """service -> sorted instance ids, of every token under ``<root>/v1/alive``."""
    async with Bus(settings) as bus:
        keys = await bus.alive(bus.keys.alive_all(), timeout_s=timeout_s)
    out: dict[str, list[str]] = defaultdict(list)
    for key in keys:
        with contextlib.suppress(ProtocolError):  # a token that is not ours is not listed
            token = bus.keys.parse_alive(key)
            out[token.service].append(token.instance)
    return {s: sorted(ids, key=_natural) for s, ids in sorted(out.items())}


def _natural(text: str) -> tuple[str, int]:
    head = text.rstrip("0123456789")
    tail = text[len(head) :]
    return head, int(tail) if tail else -1


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args, base=STATUS_DEFAULTS)
    try:
        services = asyncio.run(live_services(settings, args.timeout_s))
    except ConnectionError as exc:
        print(f"cpt status: {exc}", file=sys.stderr)
        return 1
    where = ", ".join(settings.connect) or "(no endpoint)"
    if not services:
        print(f"no live services ({settings.keys.alive_all()}) on {where}")
        return 0
    width = max(len(s) for s in services)
    print(f"live services on {where} (root {settings.root}):")
    for service, ids in services.items():
        print(f"  {service.ljust(width)}  {len(ids):>3}  {' '.join(ids)}")
    return 0
