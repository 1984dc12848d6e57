"""Benchmark: the paper's 120-run campaign (3 fields x 4 methods x 10 runs) over the bus, beside
the same campaign in process, and whether their summary cells agree.

    .venv/bin/python bench/campaign_zenoh.py [--workers 2] [--runs 10] [--connect tcp/HOST:PORT]

Without --connect the benchmark starts its own deployment (``cpt up`` on a free port: the default
deployment file, plus a world simulator if that file has none yet) and stops it afterwards.
Aim: within 3x of in process.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
import time
from pathlib import Path

from deploy.deployment import DEFAULT_FILE
from services.experiments import cli
from services.experiments.bus_runner import embedded_deployment


def campaign(out: Path, transport: str, workers: int, runs: int, connect: str | None) -> float:
    argv = [
        "campaign",
        "--fields",
        "M,S,N",
        "--methods",
        "bus,rbus,vtf,cvtf",
        "--runs",
        str(runs),
        "--seed",
        "0",
        "--workers",
        str(workers),
        "--no-progress",
        "--name",
        "bench",
        "--transport",
        transport,
        "--out",
        str(out),
    ]
    if connect and transport == "zenoh":
        argv += ["--connect", connect]
    t0 = time.perf_counter()
    code = cli.main(argv)
    if code:
        raise SystemExit(code)
    return time.perf_counter() - t0


def deployment_with_world(base: Path) -> Path:
    text = DEFAULT_FILE.read_text()
    if "[services.world_sim]" not in text:
        text += '\n[services.world_sim]\nmodule = "services.world_sim"\nids = ["sim0"]\n'
    path = base / "deployment.toml"
    path.write_text(text)
    return path


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--connect", default=None)
    args = p.parse_args()
    base = Path(tempfile.mkdtemp(prefix="cpt-bench-zenoh-"))
    with contextlib.ExitStack() as stack:
        connect = args.connect
        if connect is None:
            deployment = deployment_with_world(base)
            connect = stack.enter_context(embedded_deployment("cpt", base / "logs", deployment))
        walls = {
            t: campaign(base / t, t, args.workers, args.runs, connect) for t in ("inproc", "zenoh")
        }
    s = {t: json.loads((base / t / "summary.json").read_text()) for t in walls}
    n = sum(c["runs"] for c in s["inproc"]["cells"])
    for t, w in walls.items():
        print(
            f"{t:6s}: {n} runs, --workers {args.workers}: wall {w:.1f} s, {w / n:.2f} s per run "
            f"(mean run {s[t]['run_wall_s_mean']:.2f} s)"
        )
    print(
        f"bus / in process: {walls['zenoh'] / walls['inproc']:.2f}x; cells identical: "
        f"{s['inproc']['cells'] == s['zenoh']['cells']} -> {base}"
    )


if __name__ == "__main__":
    main()
