"""Where each process of a bus deployment spends its CPU, by category, per cycle.

    .venv/bin/python bench/profile_bus.py [--fields S --methods bus,cvtf --runs 2 --rate 250]

Starts a deployment (``cpt up`` on a free loopback port, like bench/campaign_ratio.py), attaches
py-spy (a sampling profiler; it reads the interpreter's stacks from outside, so the services run
unchanged; needs root or ptrace rights) to every service process, runs a small campaign through
the deployment, stops the profilers and prints, per process:

- its CPU over the campaign (from /proc), per cycle of the campaign (the cycles are counted from
  the campaign's records), and the share py-spy saw in Python threads; the rest is native threads
  (zenoh's Rust runtime, which py-spy without ``--native`` does not see),
- the Python samples by category (codec, zenoh calls, asyncio, physics, policy, tracker
  storage, logging, ...): each sample goes to the innermost frame that matches a category, so
  a pydantic call made by the codec counts as codec and numpy inside the step as physics,
- the top functions by own time (the innermost frame).

py-spy runs with ``--gil``: a sample is the stack of the thread holding the GIL, none when no
thread holds it. Threads blocked in a recv() or an epoll wait release the GIL, so the samples are
the process's Python work (py-spy's own idle heuristic, without ``--gil``, counts the handles'
recv() threads as busy under load). The share of a category is its share of the GIL-held time.
py-spy stops the process briefly for each sample, so the campaign runs slower than unprofiled.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from campaign_ratio import campaign, deployment, processes_cpu
from procs import deployment_processes

from services.experiments.bus_runner import embedded_deployment

# (category, regex on a frame's ``module:function``), tried on each frame from the innermost out;
# the first frame that matches any rule names the sample's category. Libraries that serve many
# callers (pydantic, msgpack, msgspec, json, numpy) match no rule, so their time goes to the
# caller: pydantic inside the codec is codec, inside the tracker's storage (JSON) storage, numpy
# inside the step physics. Building a message without validation (``model_construct``, the
# world's way) is its own category.
CATEGORIES: list[tuple[str, str]] = [
    ("logging", r"^logging\b|^services\.runtime\.logs:"),
    (
        "messages (build)",
        r"^pydantic\.main:BaseModel\.model_construct$|^protocol\.(messages|batch)",
    ),
    ("codec", r"^protocol\.(codec|fast):"),
    ("zenoh calls", r"^zenoh\b|^services\.runtime\.bus:"),
    ("numba compile or cache load", r"^(numba|llvmlite)\b"),
    (
        "physics",
        r"^services\.world_sim\."
        r"(world|plume|plume_frame|physics_kernels|wind|sensors|sensed|robots|camera):",
    ),
    ("world lockstep/glue", r"^services\.world_sim\."),
    ("policy", r"^services\.robot_agent\.(?!service:)"),
    ("agent glue", r"^services\.robot_agent\.service:"),
    ("tracker storage", r"^services\.tracker\.storage:|^sqlite3\b"),
    ("tracker", r"^services\.tracker\."),
    ("vt store", r"^services\.vt_store\."),
    ("runtime", r"^services\.runtime\."),
    ("asyncio", r"^(asyncio|uvloop|selectors)\b"),
]
_RULES = [(name, re.compile(rx)) for name, rx in CATEGORIES]
_FRAME = re.compile(r"^(?P<func>.*) \((?P<file>.*?)(?::(?P<line>\d+))?\)$")
_ROOTS = ("site-packages/", "/lib/python3.11/", str(Path(__file__).resolve().parents[1]) + "/")


def module_of(frame: str) -> tuple[str, str]:
    """(function, dotted module) of a py-spy frame ``function (file:line)``."""
    m = _FRAME.match(frame)
    if m is None:
        return frame, ""
    path = m["file"]
    for root in _ROOTS:
        if root in path:
            path = path.split(root, 1)[1]
            break
    return m["func"], path.removesuffix(".py").removesuffix("/__init__").replace("/", ".")


def category(frames: list[str]) -> str:
    for frame in reversed(frames):
        func, module = module_of(frame)
        where = f"{module}:{func}"
        for name, rx in _RULES:
            if rx.search(where):
                return name
    return "other"


def leaf(frames: list[str]) -> str:
    """The innermost frame as ``function (module)``."""
    if not frames:
        return "?"
    func, module = module_of(frames[-1])
    return f"{func} ({module})"


def read_raw(path: Path) -> list[tuple[list[str], int]]:
    """py-spy's raw (collapsed) output: ``frame;frame;... count``, outermost frame first."""
    stacks: list[tuple[list[str], int]] = []
    if not path.exists():
        return stacks
    for line in path.read_text(errors="replace").splitlines():
        head, _, count = line.rpartition(" ")
        if not head or not count.isdigit():
            continue
        frames = [f for f in head.split(";") if not f.startswith("process ")]
        frames = [f for f in frames if not f.startswith("thread ")]
        stacks.append((frames, int(count)))
    return stacks


def service_pids(endpoint: str) -> dict[str, tuple[str, int]]:
    """``module/id`` -> (module, pid) of every service process of the deployment (not
    ``cpt up`` nor its fork server)."""
    return {
        label: (p.module, p.pid)
        for label, p in deployment_processes(endpoint).items()
        if not p.module.startswith("deploy")
    }


def campaign_cycles(logs: Path) -> int:
    """The number of cycles the campaign's runs took: the simulators log each run's last ``k``."""
    total = 0
    for log in logs.glob("world_sim-*.log"):
        for line in log.read_text(errors="replace").splitlines():
            with contextlib.suppress(ValueError):
                rec = json.loads(line)
                if rec.get("msg") == "run ended" and isinstance(rec.get("k"), int):
                    total += rec["k"]
    return total


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fields", default="S")
    p.add_argument("--methods", default="bus,cvtf")
    p.add_argument("--runs", type=int, default=2)
    p.add_argument("--rate", type=int, default=100, help="py-spy samples per second")
    p.add_argument(
        "--who",
        default="world_sim,robot_agent,tracker",
        help="the service modules to profile (py-spy's own CPU is not free on two cores)",
    )
    p.add_argument("--top", type=int, default=8, help="top functions by own time per process")
    p.add_argument("--sims", type=int, default=1)
    p.add_argument("--agents", type=int, default=1)
    p.add_argument("--cycles", type=int, default=0, help="cycles of the campaign, if known")
    args = p.parse_args()
    spy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
    base = Path(tempfile.mkdtemp(prefix="cpt-bench-profile-"))
    print(
        f"profile: fields {args.fields}, methods {args.methods}, {args.runs} runs each, "
        f"py-spy at {args.rate}/s; load average {os.getloadavg()[0]:.1f}"
    )
    with embedded_deployment("cpt", base / "logs", deployment(base, args.sims, args.agents)) as ep:
        pids = service_pids(ep)
        spies = {
            name: subprocess.Popen(
                [
                    spy,
                    *("record", "--gil", "--nonblocking", "--format", "raw"),
                    *("--pid", str(pid), "--rate", str(args.rate)),
                    *("--output", str(base / f"{name.replace('/', '_')}.txt")),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            for name, (module, pid) in pids.items()
            if module in args.who.split(",")
        }
        time.sleep(1.0)  # py-spy attached
        started = processes_cpu(ep)
        t0 = time.perf_counter()
        campaign(base / "zenoh", "zenoh", args, 1, ep)
        wall = time.perf_counter() - t0
        ended = processes_cpu(ep)
        for proc in spies.values():
            proc.send_signal(signal.SIGINT)
        for proc in spies.values():
            proc.wait(timeout=30)
    cycles = args.cycles or campaign_cycles(base / "logs")
    print(
        f"campaign {wall:.1f} s over the bus, {cycles} cycles; load average "
        f"{os.getloadavg()[0]:.1f}"
    )
    print(
        "CPU s over the campaign: "
        + ", ".join(
            f"{k} {ended[k] - started.get(k, 0.0):.1f}"
            for k in sorted(ended, key=lambda k: started.get(k, 0.0) - ended[k])
        )
    )
    for name in sorted(spies, key=lambda n: started.get(n, 0.0) - ended.get(n, 0.0)):
        cpu = ended.get(name, 0.0) - started.get(name, 0.0)
        stacks = read_raw(base / f"{name.replace('/', '_')}.txt")
        total = sum(c for _, c in stacks)
        if total == 0 or cpu < 0.2:
            continue
        py_s = total / args.rate
        per = f", {1000 * cpu / cycles:.2f} ms/cycle" if cycles else ""
        print(
            f"\n{name}: {cpu:.1f} CPU-s{per}; GIL held {py_s:.1f} s ({100 * py_s / cpu:.0f} % of "
            "its CPU; the rest: native threads (zenoh's runtime) and GIL-free C calls)"
        )
        by_cat: collections.Counter[str] = collections.Counter()
        by_leaf: collections.Counter[str] = collections.Counter()
        for frames, count in stacks:
            by_cat[category(frames)] += count
            by_leaf[leaf(frames)] += count
        print("  " + ", ".join(f"{c} {100 * n / total:.0f} %" for c, n in by_cat.most_common()))
        for fn, n in by_leaf.most_common(args.top):
            print(f"    {100 * n / total:5.1f} %  {fn}")


if __name__ == "__main__":
    main()
