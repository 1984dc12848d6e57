"""``cpt``: the command line. A thin dispatcher; each command lives in its own module.

To add commands, append your module to ``COMMANDS``; it must define
``register(subparsers)``, which adds its sub-parsers and sets ``func=<callable(args) -> int>``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: tuple[str, ...] = (
    "deploy.up",  # cpt up
    "deploy.status",  # cpt status
    "deploy.router_cmd",  # cpt router
    "deploy.security.init",  # cpt security init
    "services.vt_store.cli",  # cpt store ...
    "services.experiments.cli",  # cpt run / campaign / sweep / reproduce / study
    "services.viewer.cli",  # cpt view / export
)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cpt", description="Multi-robot chemical plume tracing over Eclipse Zenoh."
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if getattr(args, "func", None) is None:
        p.print_help()
        return 2
    code = args.func(args)
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
