"""``cpt``: the command line. A thin dispatcher; each command lives in its own module.

To add commands, add your module and the command names it registers to ``COMMANDS``; the
module must define ``register(subparsers)``, which adds its sub-parsers and sets
``func=<callable(args) -> int>``.

A command imports only its own module (``cpt up`` does not load the experiments' matplotlib nor
the viewer's world model: that was 1.7 s of every deployment's start); help and unknown commands
load them all.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Each command module and the command names it registers, in help order (a test checks the
# names against the full parser).
COMMANDS: dict[str, tuple[str, ...]] = {
    "deploy.up": ("up",),
    "deploy.status": ("status",),
    "deploy.router_cmd": ("router",),
    "deploy.security.init": ("security",),  # cpt security init
    "services.vt_store.cli": ("store",),
    "services.experiments.cli": ("run", "campaign", "sweep", "reproduce", "study", "calibrate"),
    "services.viewer.cli": ("view", "export"),
}


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``cpt`` parser; with ``command`` (a known command name), only its module's commands."""
    p = argparse.ArgumentParser(
        prog="cpt", description="Multi-robot chemical plume tracing over Eclipse Zenoh."
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    owners = [m for m, names in COMMANDS.items() if command in names]
    for name in owners or COMMANDS:
        importlib.import_module(name).register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    first = argv[0] if argv and not argv[0].startswith("-") else None
    p = parser(first)
    args = p.parse_args(argv)
    if getattr(args, "func", None) is None:
        p.print_help()
        return 2
    code = args.func(args)
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
