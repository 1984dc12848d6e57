"""The replicas' checker: every live VT store replica holds the same databases, write for write.

    python -m deploy.lab.checker --connect tcp/10.47.0.1:7447 [--expect 3] [--timeout-s 30]

Asks every replica for the stats of every database (``vt/*/stats/*``) until all of the
``--expect`` replicas answer with the same size and digest (the digest covers every write a
replica holds, so equal digests mean no acknowledged write is missing from any of them), or the
timeout passes. Prints one JSON object: ``converged``, ``converge_s`` (from ``--since``, an
epoch time such as a partition's heal, else from the start of the check), ``converged_at`` and
``alive_at`` (epoch s: when they agreed; since when all ``--expect`` were alive, e.g. back from a
partition), ``replicas`` and ``databases`` (db -> replica -> [size, digest]), ``differing`` (the
databases on which the replicas still disagree). Exit code 0 if converged. Started before a
partition heals, it measures the convergence after the heal without its own start-up in it.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from typing import Any

from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.vt import VtStats
from services.runtime import Bus, SessionSettings, add_session_args, settings_from_args

CHECK_DEFAULTS = SessionSettings(mode="client", listen=())


async def snapshot(bus: Bus, timeout_s: float = 2.0) -> dict[str, dict[str, tuple[int, str]]]:
    """db -> replica -> (size, digest), from one stats query."""
    out: dict[str, dict[str, tuple[int, str]]] = {}
    for r in await bus.query(bus.keys.vt_stats(), timeout_s=timeout_s):
        if not r.ok:
            continue
        try:
            m = decode(r.payload, [VtStats])
        except ProtocolError:
            continue
        out.setdefault(m.db, {})[m.replica] = (m.size, m.digest)
    return out


def differing(snap: dict[str, dict[str, tuple[int, str]]], replicas: set[str]) -> list[str]:
    """Databases some replica lacks or holds differently."""
    return sorted(
        db for db, per in snap.items() if set(per) != replicas or len(set(per.values())) != 1
    )


async def check(
    settings: SessionSettings, expect: int, timeout_s: float, since: float | None = None
) -> dict[str, Any]:
    """``since``: a wall-clock time (e.g. the heal of a partition) ``converge_s`` counts from."""
    t0 = time.perf_counter()
    origin = since if since is not None else time.time()
    alive_at: float | None = None  # epoch s the last time every expected replica was back
    async with Bus(settings) as bus, bus.membership(bus.keys.alive_all("vt_store")) as view:
        deadline = t0 + timeout_s
        while True:
            replicas = set(bus.keys.alive_ids(view.alive, "vt_store"))
            if len(replicas) < expect:
                alive_at = None
            elif alive_at is None:
                alive_at = time.time()
            snap = await snapshot(bus)
            bad = differing(snap, replicas)
            done = len(replicas) >= expect and not bad
            if done or time.perf_counter() >= deadline:
                return {
                    "converged": done,
                    "converge_s": round(time.time() - origin, 3),
                    "converged_at": time.time() if done else None,
                    "alive_at": alive_at,
                    "replicas": sorted(replicas),
                    "databases": {
                        db: {r: list(v) for r, v in per.items()} for db, per in snap.items()
                    },
                    "differing": bad,
                }
            await asyncio.sleep(0.05)  # anti-entropy is under way: ask again shortly


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.lab.checker", description=__doc__)
    add_session_args(p, default_id="checker")
    p.add_argument("--expect", type=int, default=3, help="replicas that must take part")
    p.add_argument("--timeout-s", type=float, default=30.0)
    p.add_argument("--since", type=float, default=None, help="epoch s converge_s counts from")
    args = p.parse_args(argv)
    out = asyncio.run(
        check(
            settings_from_args(args, base=CHECK_DEFAULTS), args.expect, args.timeout_s, args.since
        )
    )
    print(json.dumps(out))
    return 0 if out["converged"] else 1


if __name__ == "__main__":
    sys.exit(main())
