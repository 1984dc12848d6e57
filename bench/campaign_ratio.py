"""The same campaign over the bus and in process, interleaved, deployment start included.

    .venv/bin/python bench/campaign_ratio.py [--fields M,S --methods bus,cvtf --runs 3]
                                             [--workers 1] [--rounds 2]
    .venv/bin/python bench/campaign_ratio.py --sims 2 --agents 2 --workers 1,2,3,4   # item 5

Each round runs the campaign in process, then over the bus, where "over the bus" is the whole
command a user types: start a deployment (``cpt up`` on a free port: router, three VT replicas,
tracker, ``--sims`` world simulators, ``--agents`` agent processes sharing robots 0-3), run the
campaign through it, stop it. The machine is shared, so the two transports alternate and the
ratio is taken per round (same load for both); the cells of every pair must be identical.
Each round prints the wall ratio and the CPU ratio (every process of the deployment counted,
this client included), the split of the bus time (start, campaign, stop), when each child of the
deployment logged its first line and declared its token, and each process's CPU.

Each round takes the ratio twice, and the two differ in what the in-process side pays:

- *campaigns run by this process*: ``cli.main`` here, as before. The bus side pays its services'
  start, imports and first use of the world's compiled kernels in every round; the in-process
  side pays its imports in round 1 only and, from round 2 on, runs on warm modules.
- *campaigns as the commands a user types*: ``python -m deploy campaign ...`` in a fresh
  process on both sides (beside the deployment's start and stop over the bus), so each pays its
  own interpreter, imports and kernels. ``--no-commands`` leaves this form out.

With ``--workers 1,2,3,4`` (and several sims/agents) it measures campaign throughput: runs per
second per worker count, over the bus, beside in process at the same worker count.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from procs import deployment_processes, process_cpu_s
from steal import Steal

from deploy.deployment import DEFAULT_FILE
from services.experiments import cli
from services.experiments.bus_runner import embedded_deployment


def deployment(base: Path, sims: int, agents: int) -> Path:
    """The default deployment with ``sims`` simulators and ``agents`` agent processes, its VT
    replicas and its tracker on fresh databases under ``base``, as the in-process side starts
    (the default files, runs/vt_store and .cpt/tracker.sqlite, keep every benchmark's runs, and
    an idle replica re-sends each database's digest every 2 s)."""
    text = DEFAULT_FILE.read_text()
    head, _, _ = text.partition("[services.world_sim]")
    replica_ids = ("vt0", "vt1", "vt2")
    replicas = "ids = [" + ", ".join(f'"{r}"' for r in replica_ids) + "]\n"
    if replicas not in head:
        raise SystemExit(f"{DEFAULT_FILE} no longer lists the replicas as {replicas!r}")
    data = ", ".join(f'{r} = ["--data", "{base / f"{r}.sqlite"}"]' for r in replica_ids)
    head = head.replace(replicas, f"{replicas}instance_args = {{ {data} }}\n")
    tracker = '[services.tracker]\nmodule = "services.tracker"\nids = ["0"]\n'
    if tracker not in head:
        raise SystemExit(f"{DEFAULT_FILE} no longer lists the tracker as {tracker!r}")
    head = head.replace(tracker, f'{tracker}args = ["--db", "{base / "tracker.sqlite"}"]\n')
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
    out: Path,
    transport: str,
    args: argparse.Namespace,
    workers: int,
    connect: str | None,
    command: bool = False,
) -> float:
    """The campaign's wall time: run by this process (``command`` false: its imports, and from
    the second round on the world's compiled kernels, are already loaded), or as the command a
    user types, ``cpt campaign ...``, in a fresh process that pays its start and imports."""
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
    if command:
        code = subprocess.run([sys.executable, "-m", "deploy", *argv], check=False).returncode
    else:
        code = cli.main(argv)
    if code:
        raise SystemExit(code)
    return time.perf_counter() - t0


def processes_cpu(endpoint: str) -> dict[str, float]:
    """CPU seconds so far of every process of the deployment at ``endpoint`` (its port is on
    each command line; its fork server is the child of ``cpt up``), by ``module/id``: where the
    bus's extra CPU goes."""
    return {label: process_cpu_s(p.pid) for label, p in deployment_processes(endpoint).items()}


def ready_times(logs: Path, t0_unix: float) -> str:
    """Per child, from its log: seconds from the bench's start of the deployment to the child's
    first log line (spawned, imports done, settings parsed) and to its liveliness token."""
    parts = []
    for log in sorted(logs.glob("*.log")):
        first = alive = None
        for line in log.read_text(errors="replace").splitlines():
            if not line.startswith("{"):
                continue
            rec = json.loads(line)
            ts = datetime.datetime.fromisoformat(rec["ts"]).timestamp() - t0_unix
            first = ts if first is None else first
            if rec.get("msg") == "alive":
                alive = ts
                break
        if first is not None and alive is not None:
            parts.append(f"{log.stem} {first:.1f}/{alive:.1f}")
    return ", ".join(parts)


def bus_campaign(
    base: Path, args: argparse.Namespace, workers: int, command: bool = False
) -> tuple[float, str]:
    """Deployment start, campaign (``command``: as ``campaign`` says), deployment stop: the wall
    time of all three, the split, the time each child took to start, and the CPU of each process
    of the deployment."""
    t0, t0_unix = time.perf_counter(), time.time()
    with contextlib.ExitStack() as stack:
        endpoint = stack.enter_context(
            embedded_deployment("cpt", base / "logs", deployment(base, args.sims, args.agents))
        )
        t1 = time.perf_counter()
        started = processes_cpu(endpoint)
        campaign(base / "zenoh", "zenoh", args, workers, endpoint, command)
        t2 = time.perf_counter()
        ended = processes_cpu(endpoint)
    t3 = time.perf_counter()
    cpu = ", ".join(
        f"{k} {started.get(k, 0.0):.1f}+{v - started.get(k, 0.0):.1f}"
        for k, v in sorted(ended.items(), key=lambda kv: -kv[1])
    )
    return t3 - t0, (
        f"start {t1 - t0:.1f} s + campaign {t2 - t1:.1f} s + stop {t3 - t2:.1f} s\n"
        f"    children: first log line / alive, s after the start: {ready_times(base / 'logs', t0_unix)}\n"
        f"    CPU s per process (start + campaign): {cpu}"
    )


def cpu_s(who: int | None = None) -> float:
    """CPU seconds of this process and of every descendant that has exited and been waited for
    (a deployment's services count once it has stopped); ``who``: only that rusage."""
    total = 0.0
    for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN) if who is None else (who,):
        r = resource.getrusage(w)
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
    p.add_argument(
        "--no-commands",
        action="store_true",
        help="only the campaigns run by this process (not also as fresh `cpt campaign` commands)",
    )
    args = p.parse_args()
    n = len(args.fields.split(",")) * len(args.methods.split(",")) * args.runs
    print(
        f"campaign: fields {args.fields}, methods {args.methods}, {args.runs} runs each = {n} "
        f"runs; bus deployment: {args.sims} simulator(s), {args.agents} agent process(es), "
        "start and stop included"
    )
    forms = [False] if args.no_commands else [False, True]
    for workers in [int(w) for w in args.workers.split(",")]:
        ratios: dict[bool, list[float]] = {f: [] for f in forms}
        cpu_ratios: dict[bool, list[float]] = {f: [] for f in forms}
        for r in range(args.rounds):
            for command in forms:
                wall, cpu = one_round(args, workers, n, r, command)
                ratios[command].append(wall)
                cpu_ratios[command].append(cpu)
        if args.rounds > 1:
            for command in forms:
                print(
                    f"  workers {workers}, {FORMS[command]}: median ratio "
                    f"{statistics.median(ratios[command]):.2f}x in wall time, "
                    f"{statistics.median(cpu_ratios[command]):.2f}x in CPU"
                )


FORMS = {
    False: "campaigns run by this process",
    True: "campaigns as the commands a user types",
}


def one_round(
    args: argparse.Namespace, workers: int, n: int, r: int, command: bool
) -> tuple[float, float]:
    """One round of one form: the campaign in process, then over the bus; the wall and CPU
    ratios."""
    base = Path(tempfile.mkdtemp(prefix="cpt-bench-ratio-"))
    c0 = cpu_s()
    with Steal() as stolen_inproc:
        inproc = campaign(base / "inproc", "inproc", args, workers, None, command)
    c1, s1 = cpu_s(), cpu_s(resource.RUSAGE_SELF)
    with Steal() as stolen_bus:
        bus, split = bus_campaign(base, args, workers, command)
    c2, s2 = cpu_s(), cpu_s(resource.RUSAGE_SELF)
    same = cells(base / "inproc") == cells(base / "zenoh")
    client = "this client" if not command else "the bench itself; the client is a child"
    print(
        f"  workers {workers} round {r + 1}, {FORMS[command]}: in process {inproc:6.1f} s "
        f"({n / inproc:.2f} runs/s), bus {bus:6.1f} s ({n / bus:.2f} runs/s), "
        f"bus / in process {bus / inproc:.2f}x, cells identical: {same}\n"
        f"    CPU: in process {c1 - c0:.1f} s, bus {c2 - c1:.1f} s ({client} "
        f"{s2 - s1:.1f} s + every process of the deployment), CPU ratio "
        f"{(c2 - c1) / (c1 - c0):.2f}x; the hypervisor took {stolen_inproc.percent:.1f} % "
        f"of the CPU time in process, {stolen_bus.percent:.1f} % over the bus\n"
        f"    bus: {split}"
    )
    return bus / inproc, (c2 - c1) / (c1 - c0)


if __name__ == "__main__":
    main()
