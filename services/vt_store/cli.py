"""``cpt store ...``: look at the VT store over the bus (the same maps a plain zenoh ``get`` sees).

    cpt store stats [--db DB] [--replica R] [--json]   # one map per (database, replica)
    cpt store ls                                        # databases, their replicas, agreement
    cpt store dump DB [--replica R] [--json]
    cpt store near DB X Y R [--k K] [--json]            # VTs starting within R m of (X, Y)

``register(subparsers)`` adds ``store`` to the ``cpt`` command (deploy/cli.py); ``main`` runs it
alone (``python -m services.vt_store.cli ...``). Bus flags as every service (``--connect`` ...).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from collections.abc import Sequence
from typing import Any

import msgpack
from rich.console import Console
from rich.table import Table

from protocol import ErrorReply, ProtocolError, decode, encode
from protocol.keys import VT_DUMP, VT_NEAR, VT_STATS, Shape, VtReplicaKey
from protocol.vt import VtNear
from services.runtime import Bus, Reply, add_session_args, settings_from_args
from services.vt_store.bus_client import START_HINT


def register(sub: Any) -> None:
    p = sub.add_parser("store", help="the VT store: stats, ls, dump, near (over the bus)")
    inner = p.add_subparsers(dest="store_command", required=True)

    s = inner.add_parser("stats", help="size, Q statistics and digest per database and replica")
    s.add_argument("--db", default="*", help="database id (default every one)")
    s.add_argument("--replica", default="*", help="replica id (default every one)")
    _common(s)

    s = inner.add_parser("ls", help="databases, the replicas holding them, whether they agree")
    _common(s)

    s = inner.add_parser("dump", help="every VT of a database, from one replica")
    s.add_argument("db")
    s.add_argument("--replica", default="*", help="replica id (default: the first to answer)")
    _common(s)

    s = inner.add_parser("near", help="VTs whose start lies within R m of (X, Y)")
    s.add_argument("db")
    s.add_argument("x", type=float)
    s.add_argument("y", type=float)
    s.add_argument("r", type=float)
    s.add_argument("--k", type=int, default=None, help="as of the start of cycle k")
    s.add_argument("--replica", default="*", help="replica id (default: the first to answer)")
    _common(s)
    p.set_defaults(func=dispatch)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the reply maps as JSON")
    p.add_argument("--timeout-s", type=float, default=3.0, help="how long to wait for replies, s")
    add_session_args(p, default_id="cli")


def dispatch(args: argparse.Namespace) -> int:
    try:
        return asyncio.run(_run(args))
    except (ConnectionError, ProtocolError) as exc:
        print(f"cpt store {args.store_command}: {exc}", file=sys.stderr)
        return 1


async def _run(args: argparse.Namespace) -> int:
    async with Bus(settings_from_args(args)) as bus:
        k = bus.keys
        cmd = args.store_command
        if cmd in ("stats", "ls"):
            replica = getattr(args, "replica", "*")
            key = k.vt_stats(args.db if cmd == "stats" else "*", replica)
            maps = await _from_every_replica(bus, key, replica, VT_STATS, args.timeout_s)
            maps.sort(key=lambda m: (m["db"], m["replica"]))
            return _print_stats(maps, args) if cmd == "stats" else _print_ls(maps, args)
        if cmd == "dump":
            key = k.vt_dump(args.db, args.replica)
            maps = await _from_every_replica(bus, key, args.replica, VT_DUMP, args.timeout_s)
            first = maps[0]["replica"]
            vts = [
                v
                for m in sorted(maps, key=lambda m: m["part"])
                if m["replica"] == first
                for v in m["vts"]
            ]
            return _print_vts(args.db, first, vts, args)
        key = k.vt_near(args.db, args.replica)
        payload = encode(VtNear(x=args.x, y=args.y, r=args.r, k=args.k))
        maps = await _from_every_replica(bus, key, args.replica, VT_NEAR, args.timeout_s, payload)
        return _print_vts(args.db, maps[0]["replica"], maps[0]["vts"], args)


async def _from_every_replica(
    bus: Bus,
    key: str,
    replica: str,
    shape: Shape[VtReplicaKey],
    timeout_s: float,
    payload: bytes | None = None,
) -> list[dict[str, Any]]:
    """Query ``key`` (to ``replica``, or ``*``) until every live replica has answered: a session
    that has just opened may not know every replica's queryable yet, although it sees their
    liveliness tokens at once. ``shape`` reads the replica's id from a reply's key."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    alive = await _settled_replicas(bus, deadline)
    if replica != "*":
        alive &= {replica}
    while True:
        replies = await bus.query(key, payload=payload, timeout_s=timeout_s)
        answered = {bus.keys.parse(shape, str(r.key)).replica for r in replies if r.ok}
        if answered >= alive or loop.time() >= deadline or any(not r.ok for r in replies):
            return _maps(key, replies)
        await asyncio.sleep(0.05)  # routes to the remaining replicas are still propagating


async def _settled_replicas(bus: Bus, deadline: float) -> set[str]:
    """The live replicas, once two snapshots 0.1 s apart agree (tokens propagate after open)."""
    loop = asyncio.get_running_loop()
    pattern = bus.keys.alive_all("vt_store")
    last: set[str] | None = None
    while True:
        now = set(bus.keys.alive_ids(await bus.alive(pattern)))
        if (now and now == last) or loop.time() >= deadline:
            return now
        last = now
        await asyncio.sleep(0.1)


def _maps(key: str, replies: list[Reply]) -> list[dict[str, Any]]:
    maps = [msgpack.unpackb(r.payload) for r in replies if r.ok]
    if maps:
        return maps
    errors = []
    for r in replies:
        if not r.ok and not r.is_timeout:
            try:
                err = decode(r.payload, [ErrorReply])
                errors.append(f"{err.code}: {err.message}")
            except ProtocolError:
                errors.append(r.payload[:200].decode("utf-8", "replace"))
    if errors:
        raise ConnectionError(f"{key}: " + "; ".join(sorted(set(errors))))
    raise ConnectionError(f"no VT store replica answered on {key}; {START_HINT}")


def _print_stats(maps: list[dict[str, Any]], args: argparse.Namespace) -> int:
    if args.json:
        print(json.dumps(maps, indent=2))
        return 0
    table = Table("db", "replica", "size", "N", "q_mean", "q_min", "q_max", "digest", "caught up")
    for m in maps:
        table.add_row(
            m["db"],
            m["replica"],
            str(m["size"]),
            str(m["capacity"]),
            f"{m['q_mean']:.4g}",
            f"{m['q_min']:.4g}",
            f"{m['q_max']:.4g}",
            m["digest"][:12],
            str(m["caught_up"]),
        )
    Console().print(table)
    return 0


def _print_ls(maps: list[dict[str, Any]], args: argparse.Namespace) -> int:
    dbs: dict[str, list[dict[str, Any]]] = {}
    for m in maps:
        dbs.setdefault(m["db"], []).append(m)
    rows = [
        {
            "db": db,
            "replicas": [m["replica"] for m in ms],
            "size": max(m["size"] for m in ms),
            "agree": len({m["digest"] for m in ms}) == 1,
        }
        for db, ms in sorted(dbs.items())
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    table = Table("db", "replicas", "size", "replicas agree")
    for r in rows:
        table.add_row(r["db"], ",".join(r["replicas"]), str(r["size"]), str(r["agree"]))
    Console().print(table)
    return 0


def _print_vts(db: str, replica: str, vts: list[dict[str, Any]], args: argparse.Namespace) -> int:
    if args.json:
        print(json.dumps({"db": db, "replica": replica, "vts": vts}, indent=2))
        return 0
    table = Table("order", "origin", "sx", "sy", "ex", "ey", "q", title=f"{db} from {replica}")
    for v in vts:
        table.add_row(
            str(v["order"]),
            v["origin"],
            f"{v['sx']:.3f}",
            f"{v['sy']:.3f}",
            f"{v['ex']:.3f}",
            f"{v['ey']:.3f}",
            f"{v['q']:.6g}",
        )
    Console().print(table)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cpt", description="the VT store over the bus")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(["store", *(argv if argv is not None else sys.argv[1:])])
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
