"""``python -m services.viewer``: the live web view of runs (see services/viewer/service.py)."""

from __future__ import annotations

import argparse

from services.runtime import add_session_args, exit_process, run_service, settings_from_args
from services.viewer.address import DEFAULT_HTTP
from services.viewer.app import add_viewer_args, entry_for, guard_of


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.viewer", description=__doc__)
    add_session_args(p)
    add_viewer_args(p)
    args = p.parse_args(argv)
    try:
        guard = guard_of(args)
    except (OSError, ValueError) as exc:
        p.error(str(exc))
    return run_service(
        "viewer",
        args.id,
        entry_for(args.http or DEFAULT_HTTP, args.vt_poll_s, guard=guard),
        settings_from_args(args),
        shutdown_s=5.0,
        ready="manual",
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
