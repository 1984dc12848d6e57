"""``cpt view`` and ``cpt export``: the viewer in this terminal, and a run as MCAP or a rosbag2.

cpt view                                   # against the local deployment (tcp/127.0.0.1:7447)
cpt view --connect tcp/10.0.0.5:7447 --http 127.0.0.1:7481
cpt export RUN --mcap run.mcap             # the tracker's record over the bus
cpt export RUN --mcap run.mcap --db .cpt/tracker.sqlite   # or from the tracker's file
cpt export RUN --rosbag run_bag            # a rosbag2 (MCAP storage) with the ROS 2 topics
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
from pathlib import Path
from typing import Any

from protocol import ProtocolError, unpack
from services.runtime import Bus, SessionSettings, add_session_args, run_service, settings_from_args
from services.viewer.address import DEFAULT_HTTP

CLIENT_DEFAULTS = SessionSettings(mode="client", listen=())


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from services.viewer.app import add_viewer_args

    v = subparsers.add_parser(
        "view",
        help="serve the live web view against a running deployment",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_session_args(v, default_id=f"view-{os.getpid()}")
    add_viewer_args(v)
    v.set_defaults(func=view)

    e = subparsers.add_parser(
        "export",
        help="write a recorded run as MCAP (Foxglove's schemas) or a rosbag2 (ROS 2 topics)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("run", help="the run's id, as `cpt run` printed it")
    out = e.add_mutually_exclusive_group(required=True)
    out.add_argument("--mcap", type=Path, metavar="FILE", help="the MCAP file to write")
    out.add_argument(
        "--rosbag",
        type=Path,
        metavar="DIR",
        help="the rosbag2 directory to write (MCAP storage, docs/ros2.md); must not exist",
    )
    e.add_argument(
        "--db",
        type=Path,
        default=None,
        metavar="FILE",
        help="read the run from a tracker SQLite file instead of asking the tracker",
    )
    e.add_argument(
        "--plume-every",
        type=int,
        default=4,
        metavar="K",
        help="one plume grid every K cycles (default 4)",
    )
    add_session_args(e, default_id="export")
    e.set_defaults(func=export_cmd)


def view(args: argparse.Namespace) -> int:
    from services.viewer.app import entry_for, guard_of

    settings = settings_from_args(args, base=CLIENT_DEFAULTS)

    def say(url: str) -> None:
        print(f"viewer: {url} (on {', '.join(settings.connect)}; Ctrl-C stops it)", flush=True)

    try:
        main = entry_for(
            args.http or DEFAULT_HTTP, args.vt_poll_s, on_url=say, guard=guard_of(args)
        )
    except (OSError, ValueError) as exc:
        print(f"cpt view: {exc}", file=sys.stderr)
        return 2
    return run_service(
        "viewer", args.id, main, settings, shutdown_s=5.0, ready="manual", log_level=args.log_level
    )


async def _record_over_bus(settings: SessionSettings, run: str) -> dict[str, Any]:
    async with Bus(settings) as bus:
        key = bus.keys.tracker_run(run)
        replies = await bus.query(key, timeout_s=5.0)
    for r in replies:
        if r.ok:
            data = unpack(r.payload)
            if isinstance(data, dict):
                return data
    where = ", ".join(settings.connect)
    raise LookupError(
        f"no tracker answered {key} on {where} within 5 s; is a deployment "
        "running there (cpt up)? or pass --db .cpt/tracker.sqlite"
    )


def _record_from_db(path: Path, run: str) -> dict[str, Any]:
    from services.tracker.storage import RunStore

    if not path.exists():
        raise LookupError(f"no tracker file {path}")
    store = RunStore(path)
    try:
        result = store.get_result(run)
        status = store.status(run)
    finally:
        store.close()
    if result is None:
        return {"run": run, "status": status or "unknown"}
    return {"run": run, "status": "ended", "result": result.to_json()}


def export_cmd(args: argparse.Namespace) -> int:
    if args.rosbag is not None and args.rosbag.exists():
        print(f"cpt export: {args.rosbag} exists already", file=sys.stderr)
        return 1
    try:
        if args.db is not None:
            rec = _record_from_db(args.db, args.run)
        else:
            rec = asyncio.run(
                _record_over_bus(settings_from_args(args, base=CLIENT_DEFAULTS), args.run)
            )
    except (LookupError, ConnectionError, ProtocolError) as exc:
        print(f"cpt export: {exc}", file=sys.stderr)
        return 1
    if rec.get("result") is None:
        print(
            f"cpt export: run {args.run} has no ended record (status {rec.get('status')})",
            file=sys.stderr,
        )
        return 1
    if args.rosbag is not None:
        from services.ros2.rosbag_export import export_rosbag

        counts = export_rosbag(rec["result"], args.rosbag, plume_every=args.plume_every)
        print(
            f"{args.rosbag}: {sum(counts.values())} messages on {len(counts)} topics "
            f"({', '.join(f'{t} {n}' for t, n in sorted(counts.items()))})"
        )
        return 0
    from services.viewer.mcap_export import export

    counts = export(rec["result"], args.mcap, plume_every=args.plume_every)
    total = sum(counts.values())
    print(
        f"{args.mcap}: {total} messages on {len(counts)} topics "
        f"({', '.join(f'{t} {n}' for t, n in sorted(counts.items()) if not t.startswith('/robot/'))}, "
        f"poses {sum(n for t, n in counts.items() if t.startswith('/robot/'))})"
    )
    return 0
