"""Recompute the study's main campaign and compare it with the committed docs/results/main/summary.json.

    .venv/bin/python bench/reproduce_main.py [--workers 2] [--transport inproc] [--keep DIR]

Runs part ``main`` of the study's plan (M, S, N x 7 methods x 30 runs, seeds 1000-1029) exactly as
``cpt study --only main`` does, into a temporary directory, and compares the new summary.json with
the committed one byte for byte, except the two wall-time lines (``wall_s``, ``run_wall_s_mean``),
which measure the machine. Prints the verdict and the duration; exit code 1 on any difference.
Takes minutes (630 runs): not part of the test suite.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

from services.experiments.execution import run_campaign
from services.experiments.study import PLAN
from services.experiments.study.parts import part_execution

COMMITTED = Path(__file__).resolve().parent.parent / "docs" / "results" / "main" / "summary.json"
WALL = re.compile(r'^\s*"(wall_s|run_wall_s_mean)": .*$', re.MULTILINE)


def masked(text: str) -> str:
    return WALL.sub(r'  "\1": <wall time>,', text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--transport", choices=("inproc", "zenoh"), default="inproc")
    ap.add_argument("--keep", type=Path, default=None, help="write here instead of a temp dir")
    args = ap.parse_args()
    part = next(p for p in PLAN if p.name == "main")
    # The committed summary records transport inproc and 2 workers: the same settings give the
    # same config block; other settings change only those two config lines.
    ex = part_execution(part, 30, transport=args.transport, workers=args.workers, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp)
        t0 = time.perf_counter()
        run_campaign(ex, part.fields, part.methods, out / "main", title=f"Study part {part.name}")
        wall = time.perf_counter() - t0
        new = masked((out / "main" / "summary.json").read_text())
    old = masked(COMMITTED.read_text())
    same = new == old
    print(
        f"main campaign: {len(part.fields) * len(part.methods) * 30} runs in {wall:.0f} s "
        f"(workers {args.workers}, {args.transport}); summary.json "
        + ("identical to the committed one (wall times aside)" if same else "DIFFERS")
    )
    if not same:
        diff = [
            (i, a, b)
            for i, (a, b) in enumerate(zip(old.splitlines(), new.splitlines(), strict=False))
            if a != b
        ]
        for i, a, b in diff[:10]:
            print(f"line {i + 1}:\n  committed {a}\n  now       {b}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
