"""Campaigns (design §5): every cell (field x method [x swept value]) x runs, with common seeds.

Run i of every cell uses seed ``base_seed + i``, so method A's run i and method B's run i see the
same world (the paired differences rely on it). A campaign is a list of ``Planned`` runs; who runs
them is a pluggable ``run_one(request) -> RunResult`` (the in-process runner, or run control over
the bus), executed by ``execute`` on a process or thread pool with a progress bar. Results already
in the campaign's SQLite store are not run again with ``resume`` (an interrupted campaign resumes).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from protocol.messages import Field_, Method, ParamValue, RunRequest
from services.experiments.overrides import Overrides
from services.experiments.paired import paired_difference
from services.experiments.sequences import memory_name, sr_by_index, table_of, table_rows, units
from services.runtime.lifeline import die_with
from services.tracker import VERSION
from services.tracker.metrics import RunMetrics, cell_summary
from services.tracker.records import RunResult
from services.tracker.storage import RunStore
from services.vt_store.fleet_memory import MAX_SEQUENCE_RUNS

RunOne = Callable[[RunRequest], RunResult]
RunSequence = Callable[[list[RunRequest]], list[RunResult]]
# Runs every unit (one run, or one fleet-memory sequence) and hands each result to the callback
# as it comes: a cluster's tasks (services/experiments/cluster.py) instead of a local pool.
RunUnits = Callable[[Sequence[list[RunRequest]], Callable[[RunResult], None]], None]
# One run after the other, results in order; a wiring may overlap one run's end with the next
# run's start (over the bus: services/experiments/bus_runner.py, ``BusRunner.run_stream``).
RunStream = Callable[[Sequence[RunRequest]], Iterator[RunResult]]


class RunControlError(RuntimeError):
    """A run could not be started, finished or fetched; the message says which and why."""


@dataclass(frozen=True)
class Cell:
    """One cell: a field, a method and, in a sweep, the swept setting."""

    field: Field_
    method: Method
    overrides: Overrides = dc_field(default_factory=Overrides)
    param: str | None = None  # the swept parameter, if any
    value: ParamValue | None = None

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.field, self.method, "" if self.param is None else f"{self.param}={self.value}")


@dataclass(frozen=True)
class Planned:
    cell: Cell
    request: RunRequest


def method_slug(method: str) -> str:
    return method.replace("+", "p")  # run ids are key chunks: no '+'


def campaign_name(config: dict[str, Any]) -> str:
    """A short stable name from the configuration, so a rerun resumes the same runs."""
    digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()
    return "c" + digest[:8]


def _cell_prefix(name: str, cell: Cell) -> str:
    tag = "" if cell.param is None else f"-v{_value_slug(cell.value)}"
    return f"{name}-{cell.field}-{method_slug(cell.method)}{tag}"


def make_request(
    name: str, cell: Cell, index: int, seed: int, base: Overrides, sequence: int = 0
) -> RunRequest:
    """Run ``index`` of a cell; with ``sequence`` K > 1 it is run index % K of the cell's
    fleet-memory sequence index // K (design §6.2)."""
    over = base.merged(cell.overrides)
    run = f"{_cell_prefix(name, cell)}-{index:03d}"[:64]
    memory: dict[str, object] = {}
    if sequence > 1:
        memory = {
            "memory": memory_name(_cell_prefix(name, cell), index // sequence),
            "memory_index": index % sequence,
        }
    return RunRequest.model_validate(
        {
            "run": run,
            "field": cell.field,
            "method": cell.method,
            "seed": seed,
            **over.request,
            "params": over.params,
            "world": over.world,
            **memory,
        }
    )


def _value_slug(value: object) -> str:
    text = str(value).replace(".", "p").replace("-", "m")
    return "".join(ch for ch in text if ch.isalnum() or ch == "_")[:12]


def plan(
    name: str,
    cells: Sequence[Cell],
    runs: int,
    base_seed: int,
    base: Overrides,
    sequence: int = 0,
) -> list[Planned]:
    """Every run of every cell; run i of each cell uses seed base_seed + i (with ``sequence``
    K > 1, in fleet-memory sequences of K consecutive seeds)."""
    if sequence > MAX_SEQUENCE_RUNS:
        raise RunControlError(
            f"--sequence {sequence}: a fleet-memory sequence holds at most {MAX_SEQUENCE_RUNS} "
            "runs (docs/vt_store.md); use more sequences per cell instead"
        )
    return [
        Planned(cell, make_request(name, cell, i, base_seed + i, base, sequence))
        for i in range(runs)
        for cell in cells
    ]


# -- execution ----------------------------------------------------------------------------


class _RateColumn(ProgressColumn):
    def render(self, task: Task) -> Text:
        elapsed = task.elapsed or 0.0
        rate = task.completed / elapsed if elapsed > 0 else 0.0
        return Text(f"{rate:.2f} runs/s", style="progress.data.speed")


def _progress(console: Console) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
    )


def execute(
    requests: Sequence[RunRequest],
    run_one: RunOne,
    *,
    workers: int = 1,
    pool: str = "process",
    store: RunStore | None = None,
    campaign: str = "",
    resume: bool = False,
    progress: bool = True,
    description: str = "runs",
    console: Console | None = None,
    on_interrupt: Callable[[], None] | None = None,
    run_sequence: RunSequence | None = None,
    run_units: RunUnits | None = None,
    run_stream: RunStream | None = None,
) -> list[RunResult]:
    """Run every request; results in request order. Each result goes into ``store`` as it comes;
    with ``resume``, requests whose result is already there (same request) are not run again.

    The runs of a fleet-memory sequence (``RunRequest.memory``) go to ``run_sequence`` as one
    unit, in order; with ``resume`` a sequence is kept only if every run of it is there (its
    memory cannot be rebuilt from a part).

    ``pool="process"`` needs a picklable ``run_one`` (a module-level function); runs over the bus
    spend their time waiting, so they use ``pool="thread"``. ``run_units``, if given, runs the
    units instead of the pool (a cluster's tasks; ``workers`` and ``pool`` are then unused).
    ``run_stream``, if given, runs them one after the other when one worker runs single runs.
    """
    done: dict[str, RunResult] = {}
    todo: list[list[RunRequest]] = []
    for unit in units(requests):
        old = [store.get_result(r.run) if store is not None and resume else None for r in unit]
        if all(o is not None and o.request == r for o, r in zip(old, unit, strict=True)):
            done.update({r.run: o for r, o in zip(unit, old, strict=True) if o is not None})
        else:
            todo.append(unit)
    sequences = any(len(u) > 1 or u[0].memory is not None for u in todo)
    if sequences and run_sequence is None and run_units is None:
        raise RunControlError("this wiring cannot run fleet-memory sequences")
    bar = _progress(console or Console(stderr=True)) if progress else None
    task = bar.add_task(description, total=len(requests), completed=len(done)) if bar else None

    def finished(result: RunResult) -> None:
        done[result.run] = result
        if store is not None:
            store.put_result(result, campaign=campaign)
        if bar is not None and task is not None:
            bar.advance(task)

    if bar is not None:
        bar.start()
    try:
        if run_units is not None:
            run_units(todo, finished)
        else:
            _run_all(todo, run_one, run_sequence, workers, pool, finished, on_interrupt, run_stream)
    finally:
        if bar is not None:
            bar.stop()
    return [done[req.run] for req in requests]


def _run_all(
    todo: Sequence[list[RunRequest]],
    run_one: RunOne,
    run_sequence: RunSequence | None,
    workers: int,
    pool: str,
    finished: Callable[[RunResult], None],
    on_interrupt: Callable[[], None] | None,
    run_stream: RunStream | None = None,
) -> None:
    # On Ctrl-C (or a failed run) ``on_interrupt`` runs before the pool is left, since leaving
    # it waits for the runs under way: over the bus it aborts them, so the wait is short.
    def submit(ex: Executor | None, unit: list[RunRequest]) -> Any:
        if unit[0].memory is None:
            return ex.submit(run_one, unit[0]) if ex else [run_one(unit[0])]
        assert run_sequence is not None
        return ex.submit(run_sequence, unit) if ex else run_sequence(unit)

    def take(out: RunResult | list[RunResult]) -> None:
        for result in out if isinstance(out, list) else [out]:
            finished(result)

    if workers <= 1 or len(todo) <= 1:
        try:
            if run_stream is not None and all(u[0].memory is None for u in todo):
                for result in run_stream([u[0] for u in todo]):
                    finished(result)
                return
            for unit in todo:
                take(submit(None, unit))
        except KeyboardInterrupt:
            if on_interrupt is not None:
                on_interrupt()
            raise
        return
    with _executor(pool, min(workers, len(todo))) as ex:
        futures = [submit(ex, unit) for unit in todo]
        try:
            for fut in as_completed(futures):
                take(fut.result())
        except BaseException:
            for fut in futures:
                fut.cancel()
            if on_interrupt is not None:
                on_interrupt()
            raise


def _executor(pool: str, workers: int) -> Executor:
    if pool == "thread":
        return ThreadPoolExecutor(max_workers=workers)
    # spawn: workers start clean (no inherited threads, sessions or locks from the parent); each
    # dies with the campaign, even one killed outright (services/runtime/lifeline.py).
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=die_with,
        initargs=(os.getpid(),),
    )


# -- summary ------------------------------------------------------------------------------


def group(
    planned: Sequence[Planned], results: Sequence[RunResult]
) -> list[tuple[Cell, list[RunResult]]]:
    """Results by cell, cells in the order they were planned."""
    by_run = {r.run: r for r in results}
    out: dict[tuple[str, str, str], tuple[Cell, list[RunResult]]] = {}
    for p in planned:
        if p.request.run in by_run:
            out.setdefault(p.cell.key, (p.cell, []))[1].append(by_run[p.request.run])
    return list(out.values())


def summarize(
    config: dict[str, Any],
    planned: Sequence[Planned],
    results: Sequence[RunResult],
    *,
    seed: int,
    wall_s: float,
    pairs: Iterable[tuple[str, str]] = (),
) -> dict[str, Any]:
    """summary.json: the issue's schema, plus paired differences in a section of their own."""
    grouped = group(planned, results)
    metrics: list[tuple[Cell, list[RunMetrics]]] = [
        (c, [r.metrics() for r in rs]) for c, rs in grouped
    ]
    cells = []
    for n, ((cell, ms), (_, rs)) in enumerate(zip(metrics, grouped, strict=True)):
        entry = cell_summary(cell.field, cell.method, ms, seed=seed)
        if any(r.request.memory is not None for r in rs):
            # Fleet memory (design §6.2): the learning curve, intervals over sequences.
            table = table_of(rs)
            entry["sr_by_index"] = sr_by_index(table, seed=seed, salt=n)
            entry["sequence_counts"] = table_rows(table)  # [first seed, position, succ, total]
        if cell.param is not None:
            entry = {"param": cell.param, "value": cell.value, **entry}
        cells.append(entry)
    paired = []
    for a, b in pairs:
        for cell_a, ms_a in metrics:
            if cell_a.method != a:
                continue
            for cell_b, ms_b in metrics:
                if (
                    cell_b.method == b
                    and cell_b.field == cell_a.field
                    and cell_b.param == cell_a.param
                    and cell_b.value == cell_a.value
                ):
                    entry = paired_difference(cell_a.field, a, ms_a, b, ms_b, seed=seed)
                    if cell_a.param is not None:
                        entry = {"param": cell_a.param, "value": cell_a.value, **entry}
                    paired.append(entry)
    wall = [r.wall_s for r in results]
    return {
        "config": config,
        "cells": cells,
        "paired": paired,
        "wall_s": wall_s,
        "run_wall_s_mean": sum(wall) / len(wall) if wall else None,
        "version": VERSION,
    }


def default_pairs(methods: Sequence[str]) -> list[tuple[str, str]]:
    """Each learning method against each baseline and control present, cvtf vs vtf (and their
    variants), rBUS vs BUS, and each baseline against the stay control (design §3.7: a method that
    does not beat stay has learned nothing useful)."""
    learners = [m for m in ("cvtf", "vtf", "cvtf+", "vtf+") if m in methods]
    refs = [m for m in ("bus", "rbus", "stay") if m in methods]
    pairs = [(a, b) for a in learners for b in refs]
    for a, b in (
        ("cvtf", "vtf"),
        ("cvtf+", "cvtf"),
        ("vtf+", "vtf"),
        ("cvtf+", "vtf+"),
        ("rbus", "bus"),
        ("bus", "stay"),
        ("rbus", "stay"),
    ):
        if a in methods and b in methods:
            pairs.append((a, b))
    return pairs


def cell_summary_for(cell: Cell, results: Sequence[RunResult], *, seed: int) -> dict[str, Any]:
    """The summary.json cell of a list of runs of one cell (``cpt run`` writes one of one run)."""
    return cell_summary(cell.field, cell.method, [r.metrics() for r in results], seed=seed)
