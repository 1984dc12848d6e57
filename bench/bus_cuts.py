"""The bus campaign with and without each cut of the bus's Python tax, side by side, same script.

    .venv/bin/python bench/bus_cuts.py [--cuts loop --fields S --methods bus,cvtf --runs 2]
                                       [--rounds 2]

A cut is an environment variable the services honour, set for the whole deployment (``cpt up``
passes its environment to its children): ``loop`` is ``CPT_EVENT_LOOP`` (asyncio's own loop
before, uvloop after; services/runtime/service.py); ``codec`` is ``CPT_FAST_CODEC`` (0 before:
every hot message through pydantic; 1 after: the compiled path of protocol/fast.py); ``tracker``
is ``CPT_TRACKER_TRUTH`` (json before: each truth frame re-encoded to JSON into SQLite and parsed
back by pydantic at the run's end; wire after: the bytes that arrived, read back by a msgspec
Struct of the fields a trajectory keeps; services/tracker/storage.py); ``air`` is
``CPT_WORLD_AIR`` (in_step before: the world moves a cycle's air after the commands are in;
ahead after: while the robots think, services/world_sim/run.py); ``truth`` is ``CPT_WORLD_TRUTH``
(each before: a TruthFrame published every cycle; batched after: a lock-step run's frames in
TruthBatches, services/world_sim/truth_batch.py); ``fork`` is ``CPT_FORKSERVER`` (0 before:
every service started by exec; 1 after: forked from ``cpt up``'s fork server,
deploy/forkserver.py); ``code`` compares whole
commits, ``--against REV`` (a detached worktree of REV on ``PYTHONPATH`` for the deployment
before, this checkout after: for cuts that have no switch of their own). Each round
runs the campaign through a fresh deployment once per side, the sides alternating (the machine
is shared: the same load for both within a round), and prints the wall time, each process's CPU
per cycle over the campaign (start excluded) and whether both sides gave identical cells.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from campaign_ratio import campaign, cells, deployment, processes_cpu
from profile_bus import campaign_cycles
from steal import Steal

from services.experiments.bus_runner import embedded_deployment

# cut -> (environment variable, value before, value after)
CUTS: dict[str, tuple[str, str, str]] = {
    "loop": ("CPT_EVENT_LOOP", "asyncio", "uvloop"),
    "codec": ("CPT_FAST_CODEC", "0", "1"),
    "tracker": ("CPT_TRACKER_TRUTH", "json", "wire"),
    "air": ("CPT_WORLD_AIR", "in_step", "ahead"),
    "truth": ("CPT_WORLD_TRUTH", "each", "batched"),
    "fork": ("CPT_FORKSERVER", "0", "1"),
}


@contextlib.contextmanager
def worktree(rev: str) -> Iterator[Path]:
    """A detached checkout of ``rev`` beside this one, removed afterwards."""
    root = Path(__file__).resolve().parent.parent
    path = Path(tempfile.mkdtemp(prefix="cpt-bench-against-")) / "tree"
    git = ["git", "-C", str(root)]
    subprocess.run([*git, "worktree", "add", "--detach", "-q", str(path), rev], check=True)
    try:
        yield path
    finally:
        subprocess.run([*git, "worktree", "remove", "--force", str(path)], check=False)


@contextlib.contextmanager
def side(env: dict[str, str], cwd: Path) -> Iterator[None]:
    """``env`` set and ``cwd`` the working directory while a side's deployment runs.

    The directory matters for the ``code`` cut: ``python -m`` puts the working directory first
    on a child's ``sys.path``, before ``PYTHONPATH``, so a deployment started from this checkout
    runs this checkout's code whatever ``PYTHONPATH`` says. Each side starts from its own fresh
    directory (as a fresh clone's deployment would: no stores of earlier benches either)."""
    saved = {k: os.environ.get(k) for k in env}
    here = Path.cwd()
    os.environ.update(env)
    os.chdir(cwd)
    try:
        yield
    finally:
        os.chdir(here)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def one_side(
    base: Path, args: argparse.Namespace, env: dict[str, str]
) -> tuple[float, dict[str, float], int]:
    """A fresh deployment under ``env``, the campaign, its stop: campaign wall time, each
    process's campaign CPU, the cycles run."""
    with (
        side(env, base),
        embedded_deployment("cpt", base / "logs", deployment(base, 1, 1)) as endpoint,
    ):
        started = processes_cpu(endpoint)
        t0 = time.perf_counter()
        campaign(base / "zenoh", "zenoh", args, 1, endpoint)
        wall = time.perf_counter() - t0
        ended = processes_cpu(endpoint)
    cpu = {k: v - started.get(k, 0.0) for k, v in ended.items()}
    return wall, cpu, campaign_cycles(base / "logs")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cuts", default="loop", help="comma-separated: " + ", ".join(CUTS))
    p.add_argument("--fields", default="S")
    p.add_argument("--methods", default="bus,cvtf")
    p.add_argument("--runs", type=int, default=2)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--baseline", default="", help="VAR=value,... set on both sides")
    p.add_argument("--against", default="", help="the commit the 'code' cut runs before")
    args = p.parse_args()
    with contextlib.ExitStack() as stack:
        if "code" in args.cuts.split(","):
            if not args.against:
                p.error("the code cut needs --against REV")
            tree = stack.enter_context(worktree(args.against))
            CUTS["code"] = ("PYTHONPATH", str(tree), "")
        compare(args)


def compare(args: argparse.Namespace) -> None:
    common = dict(kv.split("=", 1) for kv in args.baseline.split(",") if kv)
    print(
        f"load average {os.getloadavg()[0]:.1f}; campaign: fields {args.fields}, methods "
        f"{args.methods}, {args.runs} runs each; both sides: {common or 'defaults'}"
    )
    for cut in args.cuts.split(","):
        var, before, after = CUTS[cut]
        totals: dict[str, list[float]] = {before: [], after: []}
        walls: dict[str, list[float]] = {before: [], after: []}
        for r in range(args.rounds):
            out: dict[str, tuple[float, dict[str, float], int]] = {}
            dirs: dict[str, Path] = {}
            with Steal() as stolen:
                for value in (before, after) if r % 2 == 0 else (after, before):
                    dirs[value] = Path(tempfile.mkdtemp(prefix=f"cpt-bench-cuts-{cut}-"))
                    out[value] = one_side(dirs[value], args, common | {var: value})
            same = cells(dirs[before] / "zenoh") == cells(dirs[after] / "zenoh")
            print(
                f"  {cut} round {r + 1} (load {os.getloadavg()[0]:.1f}, the hypervisor took "
                f"{stolen.percent:.1f} % of the CPU time), cells identical: {same}"
            )
            for i, value in enumerate((before, after)):
                wall, cpu, cycles = out[value]
                total = sum(cpu.values())
                totals[value].append(1000 * total / cycles)
                walls[value].append(1000 * wall / cycles)
                per = ", ".join(
                    f"{k} {1000 * v / cycles:.2f}"
                    for k, v in sorted(cpu.items(), key=lambda kv: -kv[1])
                    if v >= 0.05
                )
                name = f"{var}={value}" if var != "PYTHONPATH" else ("before", "after")[i]
                print(
                    f"    {name}: {wall:5.1f} s = {1000 * wall / cycles:.2f} ms/cycle, "
                    f"{cycles} cycles, CPU {total:.1f} s = "
                    f"{1000 * total / cycles:.2f} ms/cycle; ms/cycle: {per}"
                )
        with contextlib.suppress(statistics.StatisticsError):
            b, a = statistics.median(totals[before]), statistics.median(totals[after])
            wb, wa = statistics.median(walls[before]), statistics.median(walls[after])
            print(
                f"  {cut}: median per cycle, before / after: CPU of all processes {b:.2f} / "
                f"{a:.2f} ms ({100 * (a - b) / b:+.0f} %), wall {wb:.2f} / {wa:.2f} ms "
                f"({100 * (wa - wb) / wb:+.0f} %)"
            )


if __name__ == "__main__":
    main()
