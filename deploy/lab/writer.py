"""The fault campaign's store workload and its checker (Jepsen style: a client-side history).

    python -m deploy.lab.writer write  --connect EP --db fc --rate-hz 5 --history acked.jsonl
    python -m deploy.lab.writer verify --connect EP --db fc --history acked.jsonl

``write`` writes one new VT per batch through the VT store client the robot agents use
(``BusStore``: a write returns once every live replica acknowledged it), each VT with its own
id, and appends to the history every write that *returned* (acknowledged), one JSON line each;
a write that raised is counted as not acknowledged, never recorded. It runs until SIGTERM.

``verify`` dumps the database from every live replica and prints one JSON object: writes
acknowledged, writes lost per replica (acknowledged but absent: must be 0), whether the replicas
hold the same VTs. Exit code 0 when nothing is lost and the replicas agree.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from pathlib import Path
from typing import Any

from services.runtime import Bus, SessionSettings, add_session_args, settings_from_args
from services.vt_store.bus_client import BusStore
from services.vt_store.types import Insert, VTId, WriteBatch

ORIGIN = "fc"
CAPACITY = 1_000_000  # far above what a campaign writes: nothing is evicted, all must stay
DEFAULTS = SessionSettings(mode="client", listen=())


async def write(
    settings: SessionSettings, db: str, rate_hz: float, history: Path
) -> dict[str, int]:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    counts = {"attempted": 0, "acknowledged": 0, "failed": 0}
    async with Bus(settings) as bus, BusStore(bus, wait_s=5.0) as store:
        store.create(db, CAPACITY)
        with history.open("a") as out:
            i = 0
            while not stop.is_set():
                i += 1
                vid = VTId(order=i, origin=ORIGIN)
                batch = WriteBatch(
                    k=i, actor=ORIGIN, inserts=(Insert(vid, 1.0, 1.0, 2.0, 2.0, 0.5),)
                )
                counts["attempted"] += 1
                try:
                    await store.write(db, batch)
                except (ConnectionError, TimeoutError, ValueError):
                    counts["failed"] += 1  # not acknowledged: the campaign may lose it
                else:
                    counts["acknowledged"] += 1
                    out.write(json.dumps({"order": vid.order, "origin": vid.origin}) + "\n")
                    out.flush()
                try:
                    async with asyncio.timeout(1.0 / rate_hz):
                        await stop.wait()
                except TimeoutError:
                    pass  # the write rate's pause
    return counts


async def verify(
    settings: SessionSettings, db: str, acked: set[tuple[int, str]], expect: int
) -> dict[str, Any]:
    async with Bus(settings) as bus, BusStore(bus, wait_s=30.0) as store:
        replicas = await store.wait_replicas(expect, timeout_s=60.0)
        held: dict[str, set[tuple[int, str]]] = {}
        for r in replicas:
            held[r] = {(vt.id.order, vt.id.origin) for vt in await store.dump(db, replica=r)}
    lost = {r: len(acked - ids) for r, ids in held.items()}
    same = len({frozenset(ids) for ids in held.values()}) == 1
    return {"acknowledged": len(acked), "replicas": sorted(held), "lost": lost,
            "lost_total": sum(lost.values()), "replicas_equal": same,
            "held": {r: len(ids) for r, ids in held.items()}}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.lab.writer", description=__doc__)
    p.add_argument("action", choices=("write", "verify"))
    add_session_args(p, default_id="writer")
    p.add_argument("--db", default="fault-campaign")
    p.add_argument("--rate-hz", type=float, default=5.0)
    p.add_argument("--history", type=Path, required=True)
    p.add_argument("--expect", type=int, default=3, help="verify: replicas that must answer")
    args = p.parse_args(argv)
    settings = settings_from_args(args, base=DEFAULTS)
    if args.action == "write":
        print(json.dumps(asyncio.run(write(settings, args.db, args.rate_hz, args.history))))
        return 0
    acked = {
        (r["order"], r["origin"]) for r in map(json.loads, args.history.read_text().splitlines())
    }
    out = asyncio.run(verify(settings, args.db, acked, args.expect))
    print(json.dumps(out))
    return 0 if out["lost_total"] == 0 and out["replicas_equal"] else 1


if __name__ == "__main__":
    sys.exit(main())
