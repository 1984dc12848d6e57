"""Ask a Dask scheduler what its workers do (a lab helper, run inside a lab host).

    python -m deploy.lab.dask_probe tcp://10.47.0.1:8786 [--workers N] [--busy NAME]
        [--timeout-s S]

Waits until at least N workers have joined (``--workers``) and, with ``--busy NAME``, until the
worker named NAME is processing a task; then prints one JSON line:
``{"workers": {name: address}, "processing": {name: [task keys]}}``.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any


def snapshot(client: Any) -> dict[str, Any]:
    info = client.scheduler_info(n_workers=-1)["workers"]
    names = {addr: str(w.get("name", addr)) for addr, w in info.items()}
    processing = client.processing()
    return {
        "workers": {n: a for a, n in names.items()},
        "processing": {names.get(a, a): [str(k) for k in keys] for a, keys in processing.items()},
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("address")
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--busy", default=None, metavar="NAME")
    p.add_argument("--timeout-s", type=float, default=60.0)
    args = p.parse_args()
    from distributed import Client

    deadline = time.monotonic() + args.timeout_s
    with Client(args.address, timeout=f"{args.timeout_s}s") as client:
        if args.workers:
            client.wait_for_workers(args.workers, timeout=args.timeout_s)
        while True:
            snap = snapshot(client)
            if args.busy is None or snap["processing"].get(args.busy):
                break
            if time.monotonic() > deadline:
                print(json.dumps(snap))
                return 1
            time.sleep(0.05)  # the scheduler's state, polled
    print(json.dumps(snap))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
