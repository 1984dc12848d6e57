"""``python -m services.vt_store --replica-id r0 [--data runs/vt_store] [bus flags]``: one replica."""

from __future__ import annotations

import argparse
import gc
from pathlib import Path

from protocol import check_id
from services.runtime import (
    ServiceContext,
    add_session_args,
    exit_process,
    run_service,
    settings_from_args,
)
from services.vt_store.admission import MAX_DATABASES, MAX_LEAD_CYCLES, MAX_ORPHANS, Limits
from services.vt_store.persist import Persistence
from services.vt_store.replica import Replica

DEFAULT_DATA_DIR = Path("runs/vt_store")
GC_YOUNG_THRESHOLD = 50_000  # container allocations (net) between young collections


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m services.vt_store",
        description="A VT store replica: holds, persists and serves every VT database (design §3.5).",
    )
    p.add_argument("--replica-id", default=None, help="this replica's id (default: --id), e.g. r0")
    p.add_argument(
        "--data",
        default=None,
        metavar="PATH",
        help=f"SQLite file (default {DEFAULT_DATA_DIR}/<replica-id>.sqlite)",
    )
    p.add_argument(
        "--digest-interval-s",
        type=float,
        default=0.25,
        help="how often the replica publishes its digests (anti-entropy), s",
    )
    p.add_argument(
        "--max-lead-cycles",
        type=int,
        default=MAX_LEAD_CYCLES,
        help=(
            "refuse a write whose cycle leads both its database's clock and its epoch's start "
            "by more (docs/vt_store.md)"
        ),
    )
    p.add_argument(
        "--max-orphans",
        type=int,
        default=MAX_ORPHANS,
        help="orphan VTs (deltas whose insert is unseen) per database at most",
    )
    p.add_argument(
        "--max-databases",
        type=int,
        default=MAX_DATABASES,
        help="databases this replica holds at most; a write creating one more is refused",
    )
    add_session_args(p)
    return p


def cli(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    replica_id = check_id(args.replica_id or args.id, "replica id")
    data = Path(args.data) if args.data else DEFAULT_DATA_DIR / f"{replica_id}.sqlite"
    settings = settings_from_args(args)

    async def main(ctx: ServiceContext) -> None:
        # A replica's heap is mostly long-lived CRDT records, and every write adds a few: with
        # the default threshold (700) a young collection ran every few dozen writes and the
        # older generations were rescanned as the heap grew, ~10 us a write measured
        # (docs/performance.md, item 3). Rarer young collections; the cyclic garbage a replica
        # makes is small (its records are freed by reference counting).
        gc.set_threshold(GC_YOUNG_THRESHOLD, 20, 20)
        persistence = Persistence(data)
        try:
            replica = Replica(
                replica_id,
                ctx.bus,
                persistence,
                digest_interval_s=args.digest_interval_s,
                limits=Limits(args.max_lead_cycles, args.max_orphans, args.max_databases),
                log=ctx.log,
            )
            await replica.serve(ctx)
        finally:
            persistence.close()

    return run_service(
        "vt_store",
        replica_id,
        main,
        settings,
        shutdown_s=5.0,
        ready="manual",
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
