"""The experiment commands: ``cpt run``, ``campaign``, ``sweep``, ``reproduce`` and ``study``.

``register(subparsers)`` adds them to the ``cpt`` command (deploy/cli.py); ``main`` runs them
alone (``python -m services.experiments.cli ...``). Every command takes ``--transport inproc|zenoh``,
``--workers N``, ``--set name=value`` (repeatable) and ``--config FILE.toml``; what they set is
recorded in every output.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, get_args

from rich.console import Console

from protocol.messages import Field_, Method
from protocol.methods import known_methods
from services.experiments import campaign as camp
from services.experiments import figures
from services.experiments.campaign import Cell
from services.experiments.execution import (
    CommandError,
    Execution,
    Transport,
    run_campaign,
    run_sweep,
    transport,
    validate,
)
from services.experiments.overrides import (
    PRESETS,
    OverrideError,
    Overrides,
    from_preset,
    from_sets,
    from_toml,
)
from services.experiments.sweep import (
    DECIDING_SWEEPS,
    REPRODUCE_FIELDS,
    REPRODUCE_METHODS,
    REPRODUCE_SWEEPS,
    parse_values,
)
from services.experiments.text import fmt
from services.runtime import SessionSettings
from services.runtime.credentials import SecurityDirError, session_fields
from services.vt_store.fleet_memory import MAX_SEQUENCE_RUNS

FIELDS: tuple[str, ...] = get_args(Field_)
METHODS: tuple[str, ...] = get_args(Method)
# The default is the services over the bus; `--transport inproc` wires the same cores in
# one process for speed.
DEFAULT_TRANSPORT: Transport = "zenoh"


# -- shared options -----------------------------------------------------------------------


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--transport",
        choices=("inproc", "zenoh"),
        default=None,
        help="zenoh (default): the services over the bus; inproc: the cores in this process "
        "(fast; the only one with --cluster)",
    )
    p.add_argument("--workers", type=int, default=1, help="runs at once (default %(default)s)")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a robot-agent (design §3.6), world (design §4) or run setting; repeatable",
    )
    p.add_argument(
        "--config",
        type=Path,
        action="append",
        default=[],
        metavar="FILE.toml",
        help="settings from a TOML file (before --set); repeatable",
    )
    p.add_argument(
        "--preset",
        action="append",
        default=[],
        metavar="NAME",
        help=f"a named setting before --config and --set: {', '.join(sorted(PRESETS))}; repeatable",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--connect", default=None, help="zenoh: router endpoint (default: embedded)")
    p.add_argument("--root", default="cpt", help="zenoh: key root of the deployment")
    _secured_options(p)


def _secured_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--security",
        type=Path,
        default=None,
        metavar="DIR",
        help="zenoh: join the secured deployment of DIR (cpt security init)",
    )
    p.add_argument(
        "--role", default=None, help="with --security: observer (default, read-only) or operator"
    )
    p.add_argument("--host", default=None, help="with --security: whose certificate")


def _many(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=int, default=10, help="runs per cell (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="run i of every cell uses seed + i")
    p.add_argument("--name", default=None, help="run-id prefix (default: from the configuration)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep results already in OUT/runs.sqlite for identical requests",
    )
    p.add_argument(
        "--sequence",
        type=int,
        default=0,
        metavar="K",
        help="fleet memory (design §6.2): each cell's runs in sequences of K "
        "consecutive seeds that keep their VT databases from run to run",
    )
    _cluster_option(p)


def _cluster_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cluster",
        default=None,
        metavar="local|ADDRESS",
        help="each run (each sequence) one task of a Dask cluster, the in-process cores: "
        "local (--workers processes here) or a scheduler's address (tcp://HOST:8786) whose "
        "workers run `dask worker ADDRESS --nthreads 1` (docs/experiments.md)",
    )


def _transport(args: argparse.Namespace, default: Transport = DEFAULT_TRANSPORT) -> Transport:
    """--transport as given; without it inproc with --cluster, else ``default``."""
    given: Transport | None = args.transport
    if getattr(args, "cluster", None) is not None:
        if given not in (None, "inproc"):
            raise CommandError("--cluster runs the in-process cores: drop --transport zenoh")
        return "inproc"
    return given or default


def _fields(text: str) -> list[Field_]:
    out = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in out if f not in FIELDS]
    if bad or not out:
        raise CommandError(f"--fields {text!r}: use a comma-separated subset of {','.join(FIELDS)}")
    return out  # type: ignore[return-value]


def _methods(text: str) -> list[Method]:
    out = [m.strip().lower() for m in text.split(",") if m.strip()]
    known = known_methods()  # built-in and plug-in methods (protocol.methods)
    bad = [m for m in out if m not in known]
    if bad or not out:
        raise CommandError(f"--methods {text!r}: unknown {bad}; use some of {','.join(known)}")
    return out  # type: ignore[return-value]


def _execution(args: argparse.Namespace, runs: int | None = None) -> Execution:
    """The typed settings of a command's options (``cpt run`` has no --runs: one run)."""
    over = Overrides()
    for name in args.preset:
        over = over.merged(from_preset(name))
    for path in args.config:
        over = over.merged(from_toml(path))
    return Execution(
        runs=runs if runs is not None else getattr(args, "runs", 1),
        seed=args.seed,
        overrides=over.merged(from_sets(args.sets)),
        transport=_transport(args),
        workers=args.workers,
        resume=args.resume,
        name=args.name,
        progress=not args.no_progress,
        root=args.root,
        connect=args.connect,
        sequence=getattr(args, "sequence", 0),
        security=_secured(args),
        cluster=getattr(args, "cluster", None),
    )


def _secured(args: argparse.Namespace) -> SessionSettings | None:
    """The session of ``--security DIR`` (role ``--role``, default observer), if given."""
    if getattr(args, "security", None) is None:
        return None
    try:
        fields = session_fields(args.security, args.role, args.host)
    except SecurityDirError as exc:
        raise CommandError(str(exc)) from None
    if args.connect:
        fields["connect"] = (args.connect,)
    return SessionSettings.model_validate(fields)


# -- commands -----------------------------------------------------------------------------


def cmd_run(args: argparse.Namespace) -> int:
    if args.pace is not None:
        args.sets = [*args.sets, f"pace={args.pace}"]
        if _transport(args) == "inproc":
            print(
                "cpt run: --pace paces the world service; in process it has nothing to watch "
                "and runs at full speed",
                file=sys.stderr,
            )
    ex = _execution(args)
    cell = Cell(field=_fields(args.field)[0], method=_methods(args.method)[0])
    name = args.name or f"run-s{args.seed}"
    req = camp.make_request(name, cell, 0, args.seed, ex.overrides)
    req = req.model_copy(update={"run": f"{name}-{cell.field}-{camp.method_slug(cell.method)}"})
    validate([req])
    with transport(ex) as w:
        try:
            result = w.run_one(req)
        except KeyboardInterrupt:
            if w.on_interrupt is not None:
                w.on_interrupt()
            raise
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    m = result.metrics()
    cell_json = camp.cell_summary_for(cell, [result], seed=args.seed)
    (out / "run.json").write_text(json.dumps({"metrics": cell_json, **result.to_json()}, indent=1))
    figures.trajectory(result, out / "trajectory.png")
    sr = f"{m.sr:.1%}" if m.sr is not None else "n/a"
    print(
        f"{req.run}: {result.ended.reason} at {result.ended.t_s:.1f} s; Track-Outs {m.trackouts} "
        f"(+{m.cut} cut), sr {m.successes}/{m.trackouts} = {sr}, cys {fmt(m.cys)}, "
        f"rdo {fmt(m.rdo, 3)}; wall {result.wall_s:.2f} s -> {out}/run.json, "
        f"{out}/trajectory.png"
    )
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    summary, _ = run_campaign(
        _execution(args), _fields(args.fields), _methods(args.methods), args.out
    )
    _print_cells(summary)
    print(
        f"{len(summary['cells'])} cells in {summary['wall_s']:.1f} s -> {args.out}/summary.json, "
        f"trackouts.csv, report.md, figures/"
    )
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    summary, _ = run_sweep(
        _execution(args),
        args.param,
        parse_values(args.values),
        _fields(args.field),
        _methods(args.method),
        args.out,
    )
    _print_cells(summary)
    print(f"sweep of {args.param} in {summary['wall_s']:.1f} s -> {args.out}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from services.experiments.reproduction import LEARNER_METHODS, write_reproduction

    out: Path = args.out
    t0 = time.perf_counter()
    ex = _execution(args)
    sweep_ex = _execution(args, runs=args.sweep_runs or args.runs)
    sweeps: dict[str, dict[str, Any]] = {}
    # One deployment (or cluster) for the campaign and every sweep, decided before the first run.
    learner: dict[str, Any] | None = None
    with transport(ex) as wiring:
        main, _ = run_campaign(
            ex,
            REPRODUCE_FIELDS,
            REPRODUCE_METHODS,
            out / "campaign",
            title="Campaign (the paper's Figs. 12 to 15, Table 1)",
            wiring=wiring,
        )
        if not args.no_learner:
            # The project's learner beside the paper's methods (docs/results.md section 9): one
            # fleet-memory sequence of --runs runs per field (sequences of at most ten past
            # that), on the campaign's seeds (a single run has no memory to keep: then a plain
            # campaign).
            sequence = min(ex.runs, MAX_SEQUENCE_RUNS) if ex.runs > 1 else 0
            learner, _ = run_campaign(
                dataclasses.replace(ex, sequence=sequence),
                REPRODUCE_FIELDS,
                LEARNER_METHODS,
                out / "learner",
                title="The shared learner with fleet memory (docs/results.md section 9)",
                wiring=wiring,
            )
        if not args.no_sweeps:
            for spec in REPRODUCE_SWEEPS + (DECIDING_SWEEPS if args.extra_sweeps else ()):
                sweeps[spec.param], _ = run_sweep(
                    sweep_ex,
                    spec.param,
                    spec.values,
                    spec.fields,
                    spec.methods,
                    out / f"sweep_{spec.param}",
                    title=f"Sweep of {spec.param} ({spec.figure})",
                    wiring=wiring,
                )
    write_reproduction(out, main, sweeps, time.perf_counter() - t0, learner=learner)
    print(f"reproduction in {time.perf_counter() - t0:.1f} s -> {out}/report.md")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    """The whole study: every part of ``study.PLAN`` (or ``--only``), then the tables;
    an unknown part, or (``--render-only``) a report quoting a number the files do not give, is
    a command error."""
    from services.experiments.study import StudyError, run_study, select

    try:
        run_study(
            args.out,
            select(args.only),
            runs=args.runs,
            sweep_runs=args.sweep_runs,
            deciding_runs=args.deciding_runs,
            workers=args.workers,
            transport=_transport(args, "inproc"),
            cluster=args.cluster,
            root=args.root,
            connect=args.connect,
            security=_secured(args),
            progress=not args.no_progress,
            report=args.report,
            render_only=args.render_only,
        )
    except StudyError as exc:
        raise CommandError(str(exc)) from None
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``cpt calibrate``: services/experiments/calibration.py on development seeds."""
    from services.experiments.calibration import calibrate

    if args.seed + args.runs > 9000:
        raise CommandError("cpt calibrate runs development seeds only: seed + runs <= 9000")
    summary = calibrate(
        args.out,
        trials=args.trials,
        runs=args.runs,
        seed=args.seed,
        workers=args.workers,
        progress=not args.no_progress,
    )
    if summary["trials"]:
        best = summary["trials"][summary["near_best"]["best"]]
        print(f"best trial {best['number']}: loss {best['loss']:.2f}, {best['params']}")
    print(f"default worlds' wind share in 0.3-2.0 m/s: {summary['default_wind_share']}")
    print(f"calibration in {summary['wall_s']:.1f} s -> {args.out}/summary.json")
    return 0


def _print_cells(summary: dict[str, Any]) -> None:
    console = Console()
    for c in summary["cells"]:
        tag = f"{c['param']}={c['value']} " if "param" in c else ""
        console.print(
            f"{tag}{c['field']} {c['method']:6s} sr {fmt(c['sr'], pct=True):>8s} "
            f"({c['successes']}/{c['trackouts']})  cys {fmt(c['cys_mean'])}  "
            f"rdo {fmt(c['rdo_mean'], 3)}  greedy {fmt(c['greedy_share'], pct=True)}",
            highlight=False,
        )


# -- wiring -------------------------------------------------------------------------------


def register(sub: Any) -> None:
    """Add run, campaign, sweep and reproduce to an argparse sub-parsers object."""
    p = sub.add_parser("run", help="one run: OUT/run.json and a trajectory figure")
    p.add_argument("--field", default="S", help="M, S or N")
    p.add_argument("--method", default="cvtf", help=", ".join(METHODS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--name", default=None, help="run-id prefix")
    p.add_argument(
        "--pace",
        type=float,
        default=None,
        metavar="X",
        help="lock-step at most X simulated s per wall s, to watch it (cpt up prints "
        "the viewer's URL); the result does not depend on it",
    )
    _common(p)
    p.set_defaults(func=_guarded(cmd_run), resume=False)

    p = sub.add_parser("campaign", help="fields x methods x runs: summary.json, report.md, figures")
    p.add_argument("--fields", default="M,S,N")
    p.add_argument("--methods", default="bus,rbus,vtf,cvtf")
    _common(p)
    _many(p)
    p.set_defaults(func=_guarded(cmd_campaign))

    p = sub.add_parser("sweep", help="one parameter over values (the paper's Figs. 9 to 11)")
    p.add_argument("--param", required=True, help="any design §3.6, world or run parameter")
    p.add_argument("--values", required=True, help="comma-separated values")
    p.add_argument("--field", default="S", help="field(s), comma-separated")
    p.add_argument("--method", default="cvtf", help="method(s), comma-separated")
    _common(p)
    _many(p)
    p.set_defaults(func=_guarded(cmd_sweep))

    p = sub.add_parser("reproduce", help="the paper's evaluation: campaign + sweeps + report")
    _common(p)
    _many(p)
    p.set_defaults(runs=3, workers=min(2, os.cpu_count() or 1))
    p.add_argument(
        "--sweep-runs", type=int, default=None, help="runs per sweep cell (default --runs)"
    )
    p.add_argument("--no-sweeps", action="store_true", help="the campaign only")
    p.add_argument(
        "--no-learner",
        action="store_true",
        help="without the shared learner's fleet-memory campaign (cvtf-ctx and its frozen form)",
    )
    p.add_argument(
        "--extra-sweeps",
        action="store_true",
        help="also sweep what decides the outcome (design §5): fan period, turn rate, "
        "min_nearby, detection margin, each against the controls",
    )
    p.set_defaults(func=_guarded(cmd_reproduce))
    _register_study(sub)
    _register_calibrate(sub)


def _register_calibrate(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit the world settings the paper does not give to its printed numbers (Optuna)",
    )
    p.add_argument("--out", type=Path, required=True, help="e.g. docs/results/calibration")
    p.add_argument("--trials", type=int, default=20, help="Optuna trials (each a campaign)")
    p.add_argument("--runs", type=int, default=3, help="runs per cell of each trial's campaign")
    p.add_argument("--seed", type=int, default=7000, help="development seeds only (below 9000)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_guarded(cmd_calibrate))


def _register_study(sub: Any) -> None:
    p = sub.add_parser("study", help="the whole study: every part, then its tables (docs/results)")
    p.add_argument("--out", type=Path, required=True, help="e.g. docs/results")
    p.add_argument("--runs", type=int, default=30, help="runs per cell of the main campaign")
    p.add_argument("--sweep-runs", type=int, default=20, help="runs per cell of Figs. 9-11 sweeps")
    p.add_argument(
        "--deciding-runs",
        type=int,
        default=None,
        help="runs per cell of the what-decides parts (default --sweep-runs)",
    )
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--only", default=None, help="comma list of part names (default: all)")
    p.add_argument("--transport", choices=("inproc", "zenoh"), default=None, help="default inproc")
    _cluster_option(p)
    p.add_argument(
        "--report",
        type=Path,
        default=None,
        help="a Markdown report whose <!-- study:NAME --> blocks are regenerated",
    )
    p.add_argument(
        "--render-only",
        action="store_true",
        help="no runs: render the tables from the summary files under --out",
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--connect", default=None)
    p.add_argument("--root", default="cpt")
    _secured_options(p)
    p.set_defaults(func=_guarded(cmd_study))


def _guarded(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Usage and run-control problems become one line on stderr and exit code 2, no traceback."""

    def run(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except (CommandError, OverrideError, camp.RunControlError, ConnectionError) as exc:
            print(f"cpt {args.command}: {exc}", file=sys.stderr)
            return 2

    return run


def dispatch(args: argparse.Namespace) -> int:
    func: Callable[[argparse.Namespace], int] = args.func
    return func(args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cpt", description="plume-tracing experiments")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    return dispatch(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
