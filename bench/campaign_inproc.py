"""Benchmark: the paper's 120-run campaign (3 fields x 4 methods x 10 runs) in process.

    .venv/bin/python bench/campaign_inproc.py [--workers 2] [--runs 10] [--out DIR]

Prints the campaign's wall time, the mean wall time of one run (in its worker) and the rate.
Aim: under 2 minutes with --workers 2 on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from services.experiments import cli


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="cpt-bench-inproc-"))
    t0 = time.perf_counter()
    code = cli.main(
        [
            "campaign",
            "--fields",
            "M,S,N",
            "--methods",
            "bus,rbus,vtf,cvtf",
            "--runs",
            str(args.runs),
            "--seed",
            "0",
            "--workers",
            str(args.workers),
            "--no-progress",
            "--transport",
            "inproc",
            "--out",
            str(out),
        ]
    )
    wall = time.perf_counter() - t0
    if code:
        raise SystemExit(code)
    s = json.loads((out / "summary.json").read_text())
    n = sum(c["runs"] for c in s["cells"])
    print(
        f"in-process campaign: {n} runs, --workers {args.workers}: wall {wall:.1f} s "
        f"(campaign {s['wall_s']:.1f} s), {n / s['wall_s']:.2f} runs/s, "
        f"mean run {s['run_wall_s_mean']:.2f} s in its worker -> {out}"
    )


if __name__ == "__main__":
    main()
