"""``cpt router``: run a Zenoh router in this process (same as ``python -m services.runtime.router``)."""

from __future__ import annotations

import argparse

from services.runtime import router


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "router", help="run a Zenoh router (default listen tcp/127.0.0.1:7447)", add_help=False
    )
    p.add_argument(
        "router_args", nargs=argparse.REMAINDER, help="flags of python -m services.runtime.router"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return router.main(list(args.router_args))
