"""The README's main job, timed: ``cpt reproduce`` over the bus, against the aim of 5 minutes.

    .venv/bin/python bench/reproduce_wall.py [--keep DIR] [-- extra cpt reproduce flags]

Runs the main job exactly as the README's first line does after its install (``cpt reproduce
--out DIR``: the embedded default deployment, every run over the bus, the command's defaults),
in a fresh directory that is also its working directory (a fresh clone's: the VT replicas'
runs/vt_store and the tracker's .cpt/ start empty; this checkout's hold every earlier bench's
databases, which idle replicas keep re-announcing), and prints its wall time, split into the
deployment's start and the campaign, the learner's sequences and each sweep (their ``wall_s`` from each part's
``summary.json``), with the number of runs and the runs per second of each part, and the load
before and after. The install is not counted (it is pip's, not ours). Takes 5-15 minutes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from steal import Steal

AIM_S = 300.0


def load() -> str:
    return Path("/proc/loadavg").read_text().split()[0]


def parts(out: Path) -> list[tuple[str, float, int]]:
    """(part, wall s, runs) of every summary the reproduction wrote, in the order it ran them."""
    rows = []
    for summary in sorted(out.glob("*/summary.json"), key=lambda p: p.stat().st_mtime):
        data = json.loads(summary.read_text())
        runs = sum(int(c["runs"]) for c in data["cells"])
        rows.append((summary.parent.name, float(data.get("wall_s", 0.0)), runs))
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--keep", type=Path, default=None, help="write here instead of a temp dir")
    p.add_argument("extra", nargs="*", help="more cpt reproduce flags, after --")
    args = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="cpt-bench-reproduce-"))
    out = (args.keep or work / "reproduce").resolve()
    cmd = [sys.executable, "-m", "deploy.cli", "reproduce", "--out", str(out), "--no-progress"]
    cmd += args.extra
    print(f"$ {' '.join(cmd[2:])}   (load {load()})", flush=True)
    t0 = time.perf_counter()
    with Steal() as stolen:
        code = subprocess.run(cmd, stdout=subprocess.DEVNULL, cwd=work, check=False).returncode
    wall = time.perf_counter() - t0
    if code:
        print(f"cpt reproduce exited {code}")
        return code
    rows = parts(out)
    for name, part_wall, runs in rows:
        rate = runs / part_wall if part_wall else 0.0
        print(f"  {name:16s} {part_wall:7.1f} s  {runs:4d} runs  {rate:.2f} runs/s")
    rest = wall - sum(w for _, w, _ in rows)
    print(f"  {'start, stop, report':16s} {rest:7.1f} s")
    verdict = "met" if wall <= AIM_S else "missed"
    print(
        f"  cpt reproduce: {wall:.1f} s wall, {sum(r for *_, r in rows)} runs over the bus "
        f"(aim <= {AIM_S:.0f} s): {verdict}; load {load()} at the end; the hypervisor took "
        f"{stolen.percent:.1f} % of the CPU time"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
