"""Benchmark: a distributed engine's own cost per task, Dask or Ray, on one local worker.

    .venv/bin/python bench/engine_overhead.py --engine dask [--tasks 2000] [--payload-bytes N]
    <a venv with ray>/bin/python bench/engine_overhead.py --engine ray

Needs only the engine and the standard library (Ray is not a project dependency: run this with
an interpreter that has it). Prints, per engine, the wall time per task of three kinds of task,
submitted at once and gathered as they complete, on one single-threaded worker process:

- ``noop``: no argument, returns None: the scheduling round trip alone;
- ``payload``: returns ``--payload-bytes`` bytes (default 120,000, about the pickled size of one
  campaign run's record, ``bench/cluster_throughput.py`` prints the real one): the result's trip
  back to the client added;
- ``sleep``: sleeps 5 ms: overhead = wall per task minus 5 ms, as a task doing real work sees it.

Everything binds to 127.0.0.1, Dask's HTTP server to a free port, Ray's dashboard off.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from collections.abc import Callable
from typing import Any

SLEEP_S = 0.005


def noop() -> None:
    return None


def payload(n: int) -> bytes:
    return os.urandom(n)


def nap() -> None:
    time.sleep(SLEEP_S)


def _load() -> str:
    return " ".join(open("/proc/loadavg").read().split()[:3])


def dask_engine(tasks: int, nbytes: int) -> dict[str, float]:
    from distributed import Client, LocalCluster, as_completed

    out: dict[str, float] = {}
    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.CRITICAL,  # its closing chatter is not a figure
        ) as cluster,
        Client(cluster) as client,
    ):
        client.submit(noop, pure=False).result()  # warm: the worker's first task

        def timed(fn: Callable[..., Any], *args: Any) -> float:
            t0 = time.perf_counter()
            futs = [client.submit(fn, *args, pure=False) for _ in range(tasks)]
            for f in as_completed(futs):
                f.result()
            return (time.perf_counter() - t0) / tasks

        out["noop"] = timed(noop)
        out["payload"] = timed(payload, nbytes)
        out["sleep"] = timed(nap) - SLEEP_S
    return out


def ray_engine(tasks: int, nbytes: int) -> dict[str, float]:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    ray.init(
        num_cpus=1,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
        configure_logging=False,
    )
    out: dict[str, float] = {}
    try:
        r_noop, r_payload, r_nap = (ray.remote(num_cpus=1)(f) for f in (noop, payload, nap))
        ray.get(r_noop.remote())  # warm: the worker's first task

        def timed(fn: Any, *args: Any) -> float:
            t0 = time.perf_counter()
            refs = [fn.remote(*args) for _ in range(tasks)]
            while refs:
                ready, refs = ray.wait(refs, num_returns=1)
                ray.get(ready)
            return (time.perf_counter() - t0) / tasks

        out["noop"] = timed(r_noop)
        out["payload"] = timed(r_payload, nbytes)
        out["sleep"] = timed(r_nap) - SLEEP_S
    finally:
        ray.shutdown()
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--engine", choices=("dask", "ray"), required=True)
    p.add_argument("--tasks", type=int, default=2000)
    p.add_argument("--payload-bytes", type=int, default=120_000)
    args = p.parse_args()
    before = _load()
    run = dask_engine if args.engine == "dask" else ray_engine
    fig = run(args.tasks, args.payload_bytes)
    print(
        f"{args.engine}: {args.tasks} tasks per kind on 1 worker: "
        f"noop {fig['noop'] * 1e3:.2f} ms/task, payload {args.payload_bytes} B "
        f"{fig['payload'] * 1e3:.2f} ms/task, 5 ms sleep +{fig['sleep'] * 1e3:.2f} ms/task "
        f"(load before {before}, after {_load()})"
    )


if __name__ == "__main__":
    main()
