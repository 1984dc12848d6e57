"""Benchmark: campaign throughput on a Dask cluster (``--cluster local``) against the local pool
(``--transport inproc --workers N``), and what a 10,000-run campaign would take per added host.

    .venv/bin/python bench/cluster_throughput.py [--workers 1,2,4] [--runs 3]
        [--fields M,S --methods bus,cvtf] [--time-limit-s 120]

For each worker count, the same campaign runs as a whole ``cpt campaign`` command twice, local
pool first, then ``--cluster local``, and the cells of the two must be identical. Per command:
runs/s over the campaign's execution (summary.json ``wall_s``: pool or cluster start, every run,
every write) and CPU-s per run (the command and all its processes: ``RUSAGE_CHILDREN``).

Then what is serial in the campaign process whatever the number of workers: per result, its
unpickling and its write to runs.sqlite (``put_result``), measured on the campaign's own runs;
with the engine's own cost per task (``bench/engine_overhead.py``'s Dask measurement, with a
result of the real size, unless ``--engine-overhead-ms`` is given) that is the rate no number
of hosts can pass. The estimate for 10,000 runs with H hosts of C cores is
``max(10,000 x CPU-s per run / (H x C), 10,000 x serial s per result)``.

The machine is shared: the load (/proc/loadavg) is printed beside every figure.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from services.tracker.storage import RunStore

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def campaign(out: Path, args: argparse.Namespace, workers: int, cluster: bool) -> dict[str, Any]:
    wiring = ["--cluster", "local"] if cluster else ["--transport", "inproc"]
    cmd = [sys.executable, "-m", "deploy", "campaign", "--fields", args.fields,
           "--methods", args.methods, "--runs", str(args.runs), "--seed", str(args.seed),
           "--set", f"time_limit_s={args.time_limit_s}", "--workers", str(workers),
           "--no-progress", "--name", "tp", "--out", str(out), *wiring]  # fmt: skip
    cpu0, t0, before = children_cpu(), time.perf_counter(), load()
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    s = json.loads((out / "summary.json").read_text())
    n = sum(c["runs"] for c in s["cells"])
    return {
        "runs": n,
        "command_s": wall,
        "campaign_s": s["wall_s"],
        "runs_per_s": n / s["wall_s"],
        "cpu_per_run": (children_cpu() - cpu0) / n,
        "run_wall_mean": s["run_wall_s_mean"],
        "cells": s["cells"],
        "load": f"{before} -> {load()}",
    }


def serial_per_result(db: Path, repeat: int = 20) -> tuple[float, float, int]:
    """Per result: unpickling (as the client receives it) and ``put_result``; the pickled size."""
    store = RunStore(db)
    results = store.results()
    store.close()
    blobs = [pickle.dumps(r) for r in results]
    t0 = time.perf_counter()
    for _ in range(repeat):
        for b in blobs:
            pickle.loads(b)
    unpickle = (time.perf_counter() - t0) / (repeat * len(blobs))
    with tempfile.TemporaryDirectory() as tmp:
        sink = RunStore(Path(tmp) / "runs.sqlite")
        t0 = time.perf_counter()
        for _ in range(repeat):
            for r in results:
                sink.put_result(r, campaign="bench")
        put = (time.perf_counter() - t0) / (repeat * len(results))
        sink.close()
    return unpickle, put, sum(len(b) for b in blobs) // len(blobs)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workers", default="1,2,4")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fields", default="M,S")
    p.add_argument("--methods", default="bus,cvtf")
    p.add_argument("--time-limit-s", type=float, default=120.0)
    p.add_argument("--engine-overhead-ms", type=float, default=None,
                   help="the engine's cost per task for the estimate (default: measured here)")  # fmt: skip
    p.add_argument("--cores-per-host", type=int, default=2)
    args = p.parse_args()
    base = Path(tempfile.mkdtemp(prefix="cpt-bench-cluster-"))
    rows = []
    cpu_cluster: list[float] = []
    for w in [int(x) for x in args.workers.split(",")]:
        pool = campaign(base / f"pool{w}", args, w, cluster=False)
        dask = campaign(base / f"dask{w}", args, w, cluster=True)
        same = pool["cells"] == dask["cells"]
        rows.append((w, pool, dask, same))
        cpu_cluster.append(dask["cpu_per_run"])
        for name, r in (("--transport inproc", pool), ("--cluster local  ", dask)):
            print(
                f"workers {w} {name}: {r['runs']} runs, {r['runs_per_s']:.2f} runs/s "
                f"(campaign {r['campaign_s']:.1f} s, command {r['command_s']:.1f} s), "
                f"{r['cpu_per_run']:.2f} CPU-s/run, mean run {r['run_wall_mean']:.2f} s in "
                f"its worker; load {r['load']}",
                flush=True,
            )
        print(f"workers {w}: cells identical: {same}", flush=True)
    unpickle, put, size = serial_per_result(base / "dask1" / "runs.sqlite"
                                            if (base / "dask1").exists()
                                            else base / f"dask{rows[0][0]}" / "runs.sqlite")  # fmt: skip
    if args.engine_overhead_ms is None:
        # The engine's own cost per task with a result of the real size (bench/engine_overhead.py).
        spec = importlib.util.spec_from_file_location(
            "engine_overhead", BENCH / "engine_overhead.py"
        )
        assert spec is not None
        assert spec.loader is not None
        eo = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(eo)
        fig = eo.dask_engine(500, size)
        print(
            f"dask, 500 tasks on 1 worker: noop {fig['noop'] * 1e3:.2f} ms/task, a {size} B "
            f"result {fig['payload'] * 1e3:.2f} ms/task; load {load()}"
        )
        args.engine_overhead_ms = fig["payload"] * 1e3
    overhead = args.engine_overhead_ms / 1e3
    serial = unpickle + put + overhead
    print(
        f"serial in the campaign process per result: unpickle {unpickle * 1e3:.2f} ms, "
        f"put_result {put * 1e3:.2f} ms (pickled result {size / 1e3:.0f} kB)"
        + f", engine {overhead * 1e3:.2f} ms/task"
        + f": at most {1 / serial:.0f} runs/s whatever the hosts; load {load()}"
    )
    cpu = min(cpu_cluster)  # the least loaded measurement of a run's CPU on the cluster
    for label, per_run in ((f"this bench's runs ({cpu:.2f} CPU-s)", cpu),
                           ("the study's held-out runs (3.9 CPU-s: 1,800 in 58 min, 2 cores)", 3.9)):  # fmt: skip
        est = []
        for hosts in (1, 2, 4, 8):
            compute = 10_000 * per_run / (hosts * args.cores_per_host)
            total = max(compute, 10_000 * serial)
            est.append(f"{hosts} host{'s' if hosts > 1 else ''} {total / 60:.0f} min")
        print(f"10,000 runs of {label}, {args.cores_per_host} cores/host: " + ", ".join(est))
    if not all(r[3] for r in rows):
        raise SystemExit("cells differ between the pool and the cluster")


if __name__ == "__main__":
    main()
