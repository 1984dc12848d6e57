"""Running a campaign or a sweep from typed settings: plan, validate, execute, summarise, write.

``Execution`` holds what every experiment command shares (runs, seed base, settings, wiring);
the ``cpt`` commands build one from their options, and ``cpt study`` one per part. A campaign or
sweep is then ``run_campaign(execution, fields, methods, out)`` / ``run_sweep(...)``: the summary
(summary.json's content) and the runs, with report.md, trackouts.csv and the figures under ``out``.

One deployment per command: a command that runs several campaigns or sweeps (``cpt reproduce``,
``cpt study``) opens ``transport(execution)`` once, before its first run, and hands the same
``Wiring`` to each (``wiring=``); resolving the deployment again between them could meet another
deployment started meanwhile on the default port. Without ``wiring`` a campaign or sweep opens
its own, after its requests validated and before its store is made.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from protocol.messages import Field_, Method, RunRequest
from services.experiments import campaign as camp
from services.experiments import report
from services.experiments.campaign import (
    Cell,
    Planned,
    RunOne,
    RunSequence,
    RunStream,
    RunUnits,
)
from services.experiments.overrides import OverrideError, Overrides
from services.experiments.sweep import sweep_cells
from services.runtime import SessionSettings
from services.tracker.records import RunResult
from services.tracker.storage import RunStore

Transport = Literal["inproc", "zenoh"]


class CommandError(Exception):
    """A usage problem: printed as one line, exit code 2."""


@dataclass(frozen=True)
class Execution:
    """How a campaign or sweep runs; everything but ``name``, ``resume`` and ``progress`` is
    recorded in its summary's config."""

    runs: int = 10
    seed: int = 0  # run i of every cell uses seed + i
    overrides: Overrides = field(default_factory=Overrides)
    transport: Transport = "zenoh"
    workers: int = 1
    resume: bool = False  # keep results already in out/runs.sqlite for identical requests
    name: str | None = None  # run-id prefix (default: from the configuration)
    progress: bool = True
    root: str = "cpt"  # zenoh: key root of the deployment
    connect: str | None = None  # zenoh: router endpoint (default: embedded)
    sequence: int = 0  # K > 1: fleet-memory sequences of K runs per cell (design §6.2)
    # zenoh: a secured deployment's session (--security DIR): used as is, never embedded
    security: SessionSettings | None = None
    # the in-process cores as tasks of a Dask cluster: "local" (--workers processes) or a
    # scheduler's address (services/experiments/cluster.py); transport is then "inproc"
    cluster: str | None = None


@dataclass(frozen=True)
class Wiring:
    """What runs a campaign's runs: one run, one fleet-memory sequence, the pool kind, what to
    do on an interrupt, and (on a cluster) what runs all units instead of the pool."""

    run_one: RunOne
    run_sequence: RunSequence
    pool: str
    on_interrupt: Callable[[], None] | None
    run_units: RunUnits | None = None
    run_stream: RunStream | None = None


@contextmanager
def transport(ex: Execution) -> Iterator[Wiring]:
    """The chosen wiring's run callables, pool kind and interrupt handler: over the bus, the
    deployment is decided here, once (``bus_runner.bus_transport``), and kept until the block
    ends; on a cluster, the scheduler (a local cluster started) likewise. Only ``transport``,
    ``root``, ``connect``, ``security``, ``cluster`` and ``workers`` of ``ex`` matter here."""
    if ex.cluster is not None:
        from services.experiments import cluster, inproc

        if ex.transport != "inproc":
            raise CommandError("--cluster runs the in-process cores: it takes --transport inproc")
        with cluster.connect(ex.cluster, ex.workers) as c:  # says where, even --no-progress
            yield Wiring(inproc.run, inproc.run_sequence, "cluster", c.cancel_all, c.run_units)
        return
    if ex.transport == "inproc":
        from services.experiments import inproc

        yield Wiring(inproc.run, inproc.run_sequence, "process", None)
        return
    from services.experiments.bus_runner import bus_transport

    with bus_transport(root=ex.root, connect=ex.connect, settings=ex.security) as runner:
        yield Wiring(
            runner.run_one,
            runner.run_sequence,
            "thread",
            runner.cancel_all,
            run_stream=runner.run_stream,
        )


def validate(requests: Sequence[RunRequest]) -> None:
    """Refuse bad settings before anything runs (once per distinct method and settings), and
    compute the airflow the runs will read."""
    from services.experiments.inproc import RunSetupError
    from services.experiments.inproc import validate as check

    seen: set[str] = set()
    for req in requests:
        sig = json.dumps([req.method, req.params, req.world], sort_keys=True)
        if sig not in seen:
            seen.add(sig)
            try:
                check(req)
            except RunSetupError as exc:
                raise CommandError(str(exc)) from None
    # The computed airflow (world setting airflow = "cfd", docs/world_sim.md) of each field and
    # setting, solved here once rather than by the first run that needs it.
    from services.world_sim.cfd_wind import prepare_air

    for key in sorted({json.dumps([req.field, req.world], sort_keys=True) for req in requests}):
        field, world = json.loads(key)
        prepare_air(field, world)


@contextmanager
def _wired(ex: Execution, wiring: Wiring | None) -> Iterator[Wiring]:
    if wiring is not None:  # the command's own, decided before its first run
        yield wiring
        return
    with transport(ex) as w:
        yield w


def _execute(
    ex: Execution,
    planned: Sequence[Planned],
    out: Path,
    name: str,
    description: str,
    wiring: Wiring | None,
) -> tuple[list[RunResult], float]:
    requests = [p.request for p in planned]
    validate(requests)
    t0 = time.perf_counter()
    # The deployment before the store: a refused deployment leaves nothing behind in ``out``.
    with _wired(ex, wiring) as w:
        store = RunStore(out / "runs.sqlite")
        try:
            results = camp.execute(
                requests,
                w.run_one,
                workers=ex.workers,
                pool=w.pool,
                store=store,
                campaign=name,
                resume=ex.resume,
                progress=ex.progress,
                description=description,
                on_interrupt=w.on_interrupt,
                run_sequence=w.run_sequence,
                run_units=w.run_units,
                run_stream=w.run_stream,
            )
        finally:
            store.close()
    return results, time.perf_counter() - t0


def _config(ex: Execution, command: str, **extra: Any) -> dict[str, Any]:
    out = {
        "command": command,
        **extra,
        "runs": ex.runs,
        "seed": ex.seed,
        "overrides": ex.overrides.to_json(),
        "transport": ex.transport,
        "workers": ex.workers,
    }
    if ex.cluster is not None:  # where the runs ran, not what they are: not in the name
        out["cluster"] = ex.cluster
    if ex.sequence > 1:  # only then, so the names of earlier campaigns stay what they were
        out["sequence"] = ex.sequence
    return out


def _name(ex: Execution, config: dict[str, Any]) -> str:
    if ex.name:
        return ex.name
    return camp.campaign_name(
        {k: v for k, v in config.items() if k not in ("transport", "workers", "cluster")}
    )


def run_campaign(
    ex: Execution,
    fields: Sequence[Field_],
    methods: Sequence[Method],
    out: Path,
    title: str = "Campaign",
    wiring: Wiring | None = None,
) -> tuple[dict[str, Any], list[RunResult]]:
    """A campaign's summary and its runs (``cpt study`` analyses the runs further); over
    ``wiring`` if given (the command's), else over a transport opened for it."""
    fields, methods = list(fields), list(methods)
    config = _config(ex, "campaign", fields=fields, methods=methods)
    name = _name(ex, config)
    config["name"] = name
    cells = [Cell(field=f, method=m) for f in fields for m in methods]
    planned = camp.plan(name, cells, ex.runs, ex.seed, ex.overrides, ex.sequence)
    results, wall = _execute(ex, planned, out, name, f"campaign {name}", wiring)
    summary = camp.summarize(
        config, planned, results, seed=ex.seed, wall_s=wall, pairs=camp.default_pairs(methods)
    )
    report.write_outputs(out, summary, results, title=title)
    return summary, results


def run_sweep(
    ex: Execution,
    param: str,
    values: Sequence[Any],
    fields: Sequence[Field_],
    methods: Sequence[Method],
    out: Path,
    title: str = "",
    wiring: Wiring | None = None,
) -> tuple[dict[str, Any], list[RunResult]]:
    """A sweep's summary and its runs (over ``wiring`` as ``run_campaign``)."""
    values, fields, methods = list(values), list(fields), list(methods)
    config = _config(ex, "sweep", param=param, values=values, fields=fields, methods=methods)
    name = _name(ex, config)
    config["name"] = name
    try:
        cells = sweep_cells(param, values, fields, methods)
    except OverrideError as exc:
        raise CommandError(str(exc)) from None
    planned = camp.plan(name, cells, ex.runs, ex.seed, ex.overrides, ex.sequence)
    results, wall = _execute(ex, planned, out, name, f"sweep {param}", wiring)
    summary = camp.summarize(
        config, planned, results, seed=ex.seed, wall_s=wall, pairs=camp.default_pairs(methods)
    )
    labels = {p.request.run: (param, p.cell.value) for p in planned}
    report.write_outputs(out, summary, results, labels=labels, title=title or f"Sweep of {param}")
    return summary, results
