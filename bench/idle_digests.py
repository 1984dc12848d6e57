"""An idle deployment's VT digest traffic, this checkout against another commit, side by side.

    .venv/bin/python bench/idle_digests.py --stores runs/vt_store [--against HEAD~1] [--rounds 2]

Each side starts the default deployment (campaign_ratio.py's, from a fresh directory) on copies
of ``--stores``' three replica files (vt0.sqlite, vt1.sqlite, vt2.sqlite: a checkout that has
run benchmarks holds hundreds of databases), runs nothing, and after ``--warm-s`` counts the
digests published on the bus for ``--window-s`` with a subscription of its own, and the three
replicas' CPU over the same window. A replica publishes a database's digest while it agrees with
its peers only as a heartbeat (docs/vt_store.md), so an idle deployment's count is that
heartbeat's rate.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bus_cuts import side, worktree
from campaign_ratio import deployment, processes_cpu
from steal import Steal

from services.experiments.bus_runner import embedded_deployment
from services.runtime import Bus, SessionSettings

REPLICAS = ("vt0", "vt1", "vt2")


def databases(store: Path) -> int:
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as db:
        (n,) = db.execute("SELECT COUNT(*) FROM dbs").fetchone()
    return int(n)


async def count(endpoint: str, warm_s: float, window_s: float) -> int:
    settings = SessionSettings(mode="client", connect=[endpoint], multicast_scouting=False)
    await asyncio.sleep(warm_s)  # subscribed only then: nothing of the warm-up queues up
    async with Bus(settings) as bus, bus.subscribe(bus.keys.vt_digest(), maxsize=65536) as sub:
        n = 0
        end = time.monotonic() + window_s
        while (left := end - time.monotonic()) > 0:
            try:
                async with asyncio.timeout(left):
                    await sub.get()
                n += 1
            except TimeoutError:
                break
        return n


def one_side(stores: Path, pythonpath: str, args: argparse.Namespace) -> tuple[float, float]:
    """Digests a second, and the replicas' CPU a second, of one idle deployment."""
    base = Path(tempfile.mkdtemp(prefix="cpt-bench-digests-"))
    for r in REPLICAS:
        shutil.copy(stores / f"{r}.sqlite", base / f"{r}.sqlite")
    env = {"PYTHONPATH": pythonpath} if pythonpath else {}
    with side(env, base), embedded_deployment("cpt", base / "logs", deployment(base, 1, 1)) as ep:
        before = processes_cpu(ep)
        n = asyncio.run(count(ep, args.warm_s, args.window_s))
        after = processes_cpu(ep)
    cpu = sum(after[k] - before.get(k, 0.0) for k in after if k.startswith("vt_store/"))
    return n / args.window_s, cpu / (args.warm_s + args.window_s)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stores", type=Path, required=True, help="a folder with vt0/1/2.sqlite")
    p.add_argument("--against", default="HEAD~1", help="the commit of the 'before' side")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--warm-s", type=float, default=40.0, help="idle time before counting")
    p.add_argument("--window-s", type=float, default=60.0)
    args = p.parse_args()
    stores = args.stores.resolve()
    held = ", ".join(f"{r} {databases(stores / f'{r}.sqlite')}" for r in REPLICAS)
    print(f"load average {os.getloadavg()[0]:.1f}; databases held: {held}")
    with worktree(args.against) as tree:
        for r in range(args.rounds):
            sides = ("before", "after") if r % 2 == 0 else ("after", "before")
            with Steal() as stolen:
                out = {s: one_side(stores, str(tree) if s == "before" else "", args) for s in sides}
            print(
                f"  round {r + 1} (the hypervisor took {stolen.percent:.1f} % of the CPU time): "
                + "; ".join(
                    f"{s} ({args.against if s == 'before' else 'this checkout'}) "
                    f"{out[s][0]:.1f} digests/s, replicas {100 * out[s][1]:.1f} % of a core"
                    for s in ("before", "after")
                )
            )


if __name__ == "__main__":
    main()
