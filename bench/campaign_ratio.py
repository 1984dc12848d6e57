"""The same campaign over the bus and in process, interleaved, deployment start included.

    .venv/bin/python bench/campaign_ratio.py [--fields M,S --methods bus,cvtf --runs 3]
                                             [--workers 1] [--rounds 2]
    .venv/bin/python bench/campaign_ratio.py --sims 2 --agents 2 --workers 1,2,3,4   # item 5

Each round runs the campaign in process, then over the bus, where "over the bus" is the whole
command a user types: start a deployment (``cpt up`` on a free port: router, three VT replicas,
tracker, ``--sims`` world simulators, ``--agents`` agent processes sharing robots 0-3), run the
campaign through it, stop it. The machine is shared, so the two transports alternate and the
ratio is taken per round (same load for both); the cells of every pair must be identical.

With ``--workers 1,2,3,4`` (and several sims/agents) it measures campaign throughput: runs per
second per worker count, over the bus, beside in process at the same worker count.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import resource
import statistics
import tempfile
import time
from pathlib import Path

from deploy.deployment import DEFAULT_FILE
from services.experiments import cli
from services.experiments.bus_runner import embedded_deployment


def deployment(base: Path, sims: int, agents: int) -> Path:
    """The default deployment with ``sims`` simulators and ``agents`` agent processes."""
    text = DEFAULT_FILE.read_text()
    head, _, _ = text.partition("[services.world_sim]")
    ids = ", ".join(f'"sim{i}"' for i in range(sims))
    text = head + f'[services.world_sim]\nmodule = "services.world_sim"\nids = [{ids}]\n'
    robots = [list(range(4))[i::agents] for i in range(agents)]
    ids = ", ".join(f'"robots{i}"' for i in range(agents))
    per = ", ".join(
        f'robots{i} = ["--robots", "{",".join(str(r) for r in rs)}"]' for i, rs in enumerate(robots)
    )
    text += (
        f'\n[services.robot_agent]\nmodule = "services.robot_agent"\nids = [{ids}]\n'
        f"instance_args = {{ {per} }}\n"
    )
    path = base / f"deployment-{sims}-{agents}.toml"
    path.write_text(text)
    return path


def campaign(
    out: Path, transport: str, args: argparse.Namespace, workers: int, connect: str | None
) -> float:
    argv = [
        "campaign",
        "--fields",
        args.fields,
        "--methods",
        args.methods,
        "--runs",
        str(args.runs),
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
    if connect:
        argv += ["--connect", connect]
    t0 = time.perf_counter()
    code = cli.main(argv)
    if code:
        raise SystemExit(code)
    return time.perf_counter() - t0


def bus_campaign(base: Path, args: argparse.Namespace, workers: int) -> tuple[float, str]:
    """Deployment start, campaign, deployment stop: the wall time of all three, and the split."""
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        endpoint = stack.enter_context(
            embedded_deployment("cpt", base / "logs", deployment(base, args.sims, args.agents))
        )
        t1 = time.perf_counter()
        campaign(base / "zenoh", "zenoh", args, workers, endpoint)
        t2 = time.perf_counter()
    t3 = time.perf_counter()
    return t3 - t0, f"start {t1 - t0:.1f} s + campaign {t2 - t1:.1f} s + stop {t3 - t2:.1f} s"


def cpu_s() -> float:
    """CPU seconds of this process and of every descendant that has exited and been waited for
    (a deployment's services count once it has stopped)."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


def cells(out: Path) -> list[dict[str, object]]:
    data = json.loads((out / "summary.json").read_text())
    out_cells: list[dict[str, object]] = data["cells"]
    return out_cells


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fields", default="M,S")
    p.add_argument("--methods", default="bus,cvtf")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--workers", default="1", help="one count, or a list: 1,2,3,4")
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--sims", type=int, default=1)
    p.add_argument("--agents", type=int, default=1)
    args = p.parse_args()
    n = len(args.fields.split(",")) * len(args.methods.split(",")) * args.runs
    print(
        f"campaign: fields {args.fields}, methods {args.methods}, {args.runs} runs each = {n} "
        f"runs; bus deployment: {args.sims} simulator(s), {args.agents} agent process(es), "
        "start and stop included"
    )
    for workers in [int(w) for w in args.workers.split(",")]:
        ratios = []
        for r in range(args.rounds):
            base = Path(tempfile.mkdtemp(prefix="cpt-bench-ratio-"))
            c0 = cpu_s()
            inproc = campaign(base / "inproc", "inproc", args, workers, None)
            c1 = cpu_s()
            bus, split = bus_campaign(base, args, workers)
            c2 = cpu_s()
            same = cells(base / "inproc") == cells(base / "zenoh")
            ratios.append(bus / inproc)
            print(
                f"  workers {workers} round {r + 1}: in process {inproc:6.1f} s "
                f"({n / inproc:.2f} runs/s), bus {bus:6.1f} s ({n / bus:.2f} runs/s), "
                f"bus / in process {bus / inproc:.2f}x, cells identical: {same}\n"
                f"    bus: {split}; CPU: in process {c1 - c0:.1f} s, bus {c2 - c1:.1f} s "
                "(every process of the deployment)"
            )
        if args.rounds > 1:
            print(f"  workers {workers}: median ratio {statistics.median(ratios):.2f}x")


if __name__ == "__main__":
    main()
