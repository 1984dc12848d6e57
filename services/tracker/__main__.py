"""``python -m services.tracker``: the tracker service (see services/tracker/service.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from services.runtime import (
    ServiceContext,
    add_session_args,
    exit_process,
    run_service,
    settings_from_args,
)
from services.tracker.service import (
    DEFAULT_COMMIT_S,
    DEFAULT_GRACE_S,
    DEFAULT_WORLD_GRACE_S,
    main,
)


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.tracker", description=__doc__)
    add_session_args(p)
    p.add_argument(
        "--db",
        type=Path,
        default=Path(".cpt/tracker.sqlite"),
        help="SQLite file the runs persist to (default .cpt/tracker.sqlite)",
    )
    p.add_argument(
        "--grace-s",
        type=float,
        default=DEFAULT_GRACE_S,
        help="wait this long after a run's end for the robots' last records",
    )
    p.add_argument("--commit-s", type=float, default=DEFAULT_COMMIT_S)
    p.add_argument(
        "--world-grace-s",
        type=float,
        default=DEFAULT_WORLD_GRACE_S,
        help="a simulator whose token is gone this long is dead: its runs end aborted",
    )
    args = p.parse_args(argv)

    async def entry(ctx: ServiceContext) -> None:
        await main(ctx, args.db, args.grace_s, args.commit_s, args.world_grace_s)

    return run_service(
        "tracker",
        args.id,
        entry,
        settings_from_args(args),
        shutdown_s=5.0,
        ready="manual",
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
