"""``run_study``: the study as a library call; ``cpt study`` builds its arguments from its options.

Every part of the plan (or the chosen ones) runs as a campaign or sweep with ``resume``, gets its
study.json and figures, then ``tables.md`` and the report's generated blocks are rendered from the
files under ``out`` alone.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import services.experiments.study.figures as study_figures
import services.experiments.study.tables as study_tables
from services.experiments.execution import Execution, Transport, Wiring, run_campaign, run_sweep
from services.experiments.execution import transport as open_transport  # `transport` is an arg
from services.experiments.study.mechanism import main_results, part_study, write_study_json
from services.experiments.study.parts import PLAN, Part, StudyError, part_execution, part_runs
from services.experiments.study.quotes import quotes
from services.runtime import SessionSettings
from services.tracker.records import RunResult


def run_part(
    out: Path,
    part: Part,
    runs: int,
    *,
    transport: Transport = "inproc",
    workers: int = 2,
    progress: bool = True,
    root: str = "cpt",
    connect: str | None = None,
    security: SessionSettings | None = None,
    wiring: Wiring | None = None,
    cluster: str | None = None,
) -> tuple[dict[str, Any], list[RunResult]]:
    """One part into ``out/<part>``: summary.json and the campaign outputs, study.json, figures
    (over ``wiring``, the study's deployment, if given; else over one opened for the part)."""
    ex = part_execution(
        part,
        runs,
        transport=transport,
        workers=workers,
        progress=progress,
        root=root,
        connect=connect,
        security=security,
        cluster=cluster,
    )
    dest = out / part.name
    if part.param is None:
        summary, results = run_campaign(
            ex, part.fields, part.methods, dest, title=f"Study part {part.name}", wiring=wiring
        )
    else:
        summary, results = run_sweep(
            ex,
            part.param,
            part.values,
            part.fields,
            part.methods,
            dest,
            title=f"Study part {part.name}: {part.question}",
            wiring=wiring,
        )
    main = (
        main_results(out, part.fields, part.controls_from_main) if part.controls_from_main else []
    )
    data = part_study(part, results, seed=part.seed, main=main)
    write_study_json(dest / "study.json", data)
    if part.param is None:
        study_figures.paired_forest(
            summary["paired"], study_tables.KEY_PAIRS, dest / "figures" / "paired.png"
        )
        study_figures.bias_bars(data["mechanism"], summary["cells"], dest / "figures" / "bias.png")
        for f in part.fields:
            study_figures.trackout_atlas(
                results, f, ("bus", "stay", "cvtf", "cvtf+"), dest / "figures" / f"atlas_{f}.png"
            )
    else:
        study_figures.sweep_lines(summary["cells"], dest / "figures" / "lines.png", part.param)
    return summary, results


def run_study(
    out: Path,
    parts: Sequence[Part] = PLAN,
    *,
    runs: int = 30,
    sweep_runs: int = 20,
    deciding_runs: int | None = None,
    workers: int = 2,
    transport: Transport = "inproc",
    root: str = "cpt",
    connect: str | None = None,
    security: SessionSettings | None = None,
    cluster: str | None = None,
    progress: bool = True,
    report: Path | None = None,
    render_only: bool = False,
) -> float:
    """Run ``parts`` (none with ``render_only``), then render the tables; the wall time in s.

    ``runs`` per cell of the main campaigns, ``sweep_runs`` of the Figs. 9-11 sweeps,
    ``deciding_runs`` of the what-decides parts (default ``sweep_runs``); ``report`` is a
    Markdown file whose ``<!-- study:NAME -->`` blocks are regenerated; ``security`` the session
    of a secured deployment (``cpt study --security DIR --role operator``); ``cluster``
    ``local`` (one local Dask cluster started for every part) or a scheduler's address
    (``--cluster``).
    """
    t0 = time.perf_counter()
    todo = list(parts) if not render_only else []
    if todo:  # one deployment for every part, decided before the first run
        where = Execution(
            transport=transport,
            workers=workers,
            progress=progress,
            root=root,
            connect=connect,
            security=security,
            cluster=cluster,
        )
        with open_transport(where) as wiring:
            for part in todo:
                t_part = time.perf_counter()
                n = part_runs(part, runs, sweep_runs, deciding_runs)
                _, results = run_part(
                    out,
                    part,
                    n,
                    transport=transport,
                    workers=workers,
                    progress=progress,
                    root=root,
                    connect=connect,
                    security=security,
                    cluster=cluster,
                    wiring=wiring,
                )
                print(
                    f"study part {part.name}: {len(results)} runs in "
                    f"{time.perf_counter() - t_part:.1f} s -> {out / part.name}",
                    flush=True,
                )
    blocks = study_tables.render(out, PLAN, workers)
    study_tables.learning_figures(out)
    missing = study_tables.write(out, blocks, report, quotes(out, PLAN))
    if missing:
        what = (
            f"{report} quotes numbers the study files under {out} do not give: {', '.join(missing)}"
        )
        if render_only:  # nothing ran, so nothing can fill them: the report is wrong
            raise StudyError(what)
        print(f"study: {what}")
    wall = time.perf_counter() - t0
    print(f"study in {wall:.1f} s -> {out}/tables.md" + (f", {report}" if report else ""))
    return wall
