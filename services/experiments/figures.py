"""Figures like the paper's (Section 5), drawn with matplotlib's Agg backend into PNG files.

- ``sr_bars``: success rate per field and method, successes/total written on each bar, bootstrap
  95 % interval as an error bar (Fig. 12a).
- ``cys_boxes``: per-run cys box plots, whiskers 1.0 x IQR as in Fig. 12b, the mean under each box.
- ``trajectory``: one run's robot paths, one colour per robot, every Track-Out drawn thick (green
  success, red failure, grey cut), source, start and end points (Figs. 13 to 15).
- ``sweep_bars``: sr per swept value with successes/total on the bars (Fig. 11).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.lines import Line2D

from protocol.base import ARENA_X_M, ARENA_Y_M
from services.tracker.records import RunResult

METHOD_ORDER = ("bus", "rbus", "vtf", "cvtf", "stay", "vtf+", "cvtf+")
METHOD_LABEL = {
    "bus": "BUS",
    "rbus": "rBUS",
    "vtf": "VTF",
    "cvtf": "cVTF",
    "stay": "stay",
    "vtf+": "VTF+",
    "cvtf+": "cVTF+",
}
METHOD_COLOUR = {
    "bus": "#4c72b0",
    "rbus": "#55a868",
    "vtf": "#dd8452",
    "cvtf": "#c44e52",
    "stay": "#8c8c8c",
    "vtf+": "#f0b27a",
    "cvtf+": "#8172b3",
}
ROBOT_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
)
OUTCOME_COLOUR = {"success": "#2ca02c", "failure": "#d62728", "cut": "#7f7f7f"}
FIELD_ORDER = ("M", "S", "N")


def _ordered(values: Sequence[str], order: Sequence[str]) -> list[str]:
    return sorted(set(values), key=lambda v: (order.index(v) if v in order else len(order), v))


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _grouped_bars(
    ax: Any,
    groups: list[str],
    methods: list[str],
    cell: Mapping[tuple[str, str], Mapping[str, Any]],
) -> None:
    width = 0.8 / max(1, len(methods))
    for j, method in enumerate(methods):
        for i, g in enumerate(groups):
            c = cell.get((g, method))
            if c is None or c.get("sr") is None:
                continue
            x = i + (j - (len(methods) - 1) / 2) * width
            sr = float(c["sr"])
            ax.bar(
                x,
                sr,
                width * 0.92,
                color=METHOD_COLOUR.get(method, "#333333"),
                label=METHOD_LABEL.get(method, method) if i == 0 else None,
            )
            ci = c.get("sr_ci95")
            if ci is not None:
                ax.errorbar(
                    x,
                    sr,
                    yerr=[[sr - ci[0]], [ci[1] - sr]],
                    fmt="none",
                    ecolor="black",
                    elinewidth=0.8,
                    capsize=2,
                )
            top = ci[1] if ci is not None else sr
            ax.text(
                x,
                top + 0.015,
                f"{c['successes']}/{c['trackouts']}",
                ha="center",
                va="bottom",
                fontsize=7,
                rotation=90 if len(methods) > 4 else 0,
            )
    ax.set_xticks(range(len(groups)), groups)
    ax.set_ylim(0.0, 1.12)
    ax.set_ylabel("success rate sr")
    ax.grid(axis="y", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # no bar at all: no Track-Out in any cell
        ax.legend(fontsize=8, ncol=min(len(methods), 4), loc="upper right", frameon=False)


def sr_bars(cells: Sequence[Mapping[str, Any]], path: Path, title: str = "") -> Path:
    """Fig. 12a: sr per field (groups) and method (bars), successes/total on each bar."""
    fields = _ordered([c["field"] for c in cells], FIELD_ORDER)
    methods = _ordered([c["method"] for c in cells], METHOD_ORDER)
    by = {(c["field"], c["method"]): c for c in cells}
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(fields) * max(1, len(methods)) / 4, 4.0))
    _grouped_bars(
        ax,
        [f"{f} group" for f in fields],
        methods,
        {(f"{f} group", m): v for (f, m), v in by.items()},
    )
    ax.set_title(title or "Track-Out success rate (95 % bootstrap CI over runs)")
    return _save(fig, path)


def cys_boxes(cells: Sequence[Mapping[str, Any]], path: Path, title: str = "") -> Path:
    """Fig. 12b: box plots of per-run cys, whiskers 1.0 IQR, the mean written below each box."""
    fields = _ordered([c["field"] for c in cells], FIELD_ORDER)
    methods = _ordered([c["method"] for c in cells], METHOD_ORDER)
    by = {(c["field"], c["method"]): c for c in cells}
    fig, axes = plt.subplots(
        1,
        len(fields),
        figsize=(1.0 + 0.8 * len(methods) * len(fields), 4.0),
        sharey=True,
        squeeze=False,
    )
    for ax, f in zip(axes[0], fields, strict=True):
        data, labels, means = [], [], []
        for m in methods:
            c = by.get((f, m))
            vals = [v for v in (c or {}).get("cys_per_run", []) if v is not None]
            data.append(vals if vals else [float("nan")])
            labels.append(METHOD_LABEL.get(m, m))
            means.append(c.get("cys_mean") if c else None)
        box = ax.boxplot(data, whis=1.0, patch_artist=True, widths=0.6)
        for patch, m in zip(box["boxes"], methods, strict=True):
            patch.set_facecolor(METHOD_COLOUR.get(m, "#cccccc"))
            patch.set_alpha(0.6)
        # the mean under each box, in its tick label (as the paper writes it at the bottom)
        ticks = [
            f"{lab}\n{'–' if mean is None else f'{mean:.2f}'}"
            for lab, mean in zip(labels, means, strict=True)
        ]
        ax.set_xticks(range(1, len(labels) + 1), ticks, fontsize=8)
        ax.set_title(f"{f} group")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("cys (cycles per successful Track-Out)")
    fig.suptitle(
        title or "Time-efficiency cys per run (whiskers 1.0 IQR; mean at the bottom)", fontsize=10
    )
    return _save(fig, path)


def sweep_bars(cells: Sequence[Mapping[str, Any]], path: Path, param: str, title: str = "") -> Path:
    """Fig. 11: sr per swept value (groups) and method (bars), successes/total on the bars."""
    values: list[str] = []
    for c in cells:
        if str(c["value"]) not in values:
            values.append(str(c["value"]))
    methods = _ordered([c["method"] for c in cells], METHOD_ORDER)
    fields = _ordered([c["field"] for c in cells], FIELD_ORDER)
    by = {
        (f"{param}={c['value']}" + ("" if len(fields) == 1 else f" {c['field']}"), c["method"]): c
        for c in cells
    }
    groups = [
        f"{param}={v}" + ("" if len(fields) == 1 else f" {f}") for f in fields for v in values
    ]
    fig, ax = plt.subplots(figsize=(1.6 + 1.2 * len(groups) * max(1, len(methods)) / 2, 4.0))
    _grouped_bars(ax, groups, methods, by)
    ax.set_title(title or f"sr over {param} (field {', '.join(fields)})")
    return _save(fig, path)


def trajectory(result: RunResult, path: Path, title: str = "") -> Path:
    """Figs. 13 to 15: paths per robot, Track-Outs highlighted by outcome, source, start, end."""
    traj = result.trajectory
    fig, ax = plt.subplots(figsize=(7.0, 6.3))
    ax.set_xlim(0.0, ARENA_X_M)
    ax.set_ylim(0.0, ARENA_Y_M)
    ax.set_aspect("equal")
    ax.plot([0, ARENA_X_M, ARENA_X_M, 0, 0], [0, 0, ARENA_Y_M, ARENA_Y_M, 0], color="black", lw=1.5)
    index = {k: i for i, k in enumerate(traj.k)}
    for robot, pts in sorted(traj.xy.items()):
        colour = ROBOT_COLOURS[robot % len(ROBOT_COLOURS)]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, color=colour, lw=0.9, alpha=0.8, label=f"robot {robot}")
    for rec in result.trackouts:
        pts = traj.xy.get(rec.robot, ())
        seg = [
            pts[index[k]] for k in traj.k if rec.k_start <= k <= rec.k_end and index[k] < len(pts)
        ]
        if len(seg) < 2:
            seg = [(rec.start.x, rec.start.y), (rec.end.x, rec.end.y)]
        xs, ys = zip(*seg, strict=True)
        ax.plot(
            xs, ys, color=OUTCOME_COLOUR[rec.outcome], lw=2.6, alpha=0.75, solid_capstyle="round"
        )
        ax.plot(rec.start.x, rec.start.y, marker="o", ms=2.5, color="black")
    src = result.started.source_at
    ax.plot(src.x, src.y, marker="*", ms=16, color="gold", mec="black", zorder=5)
    for setup in result.started.robots:
        colour = ROBOT_COLOURS[setup.robot % len(ROBOT_COLOURS)]
        ax.plot(setup.start.x, setup.start.y, marker="^", ms=9, color=colour, mec="black", zorder=4)
        ax.plot(setup.end.x, setup.end.y, marker="s", ms=8, color=colour, mec="black", zorder=4)
    m = result.metrics()
    handles = [
        Line2D(
            [],
            [],
            color=OUTCOME_COLOUR["success"],
            lw=2.6,
            label=f"Track-Out success ({m.successes})",
        ),
        Line2D(
            [],
            [],
            color=OUTCOME_COLOUR["failure"],
            lw=2.6,
            label=f"Track-Out failure ({m.trackouts - m.successes})",
        ),
        Line2D([], [], marker="*", ms=12, color="gold", mec="black", ls="", label="source"),
        Line2D([], [], marker="^", ms=8, color="white", mec="black", ls="", label="start"),
        Line2D([], [], marker="s", ms=8, color="white", mec="black", ls="", label="end"),
    ]
    if m.cut:
        handles.insert(
            2, Line2D([], [], color=OUTCOME_COLOUR["cut"], lw=2.6, label=f"cut ({m.cut})")
        )
    robot_handles, _ = ax.get_legend_handles_labels()
    # below the arena, so it never hides a path, a start or an end point
    ax.legend(
        handles=list(robot_handles) + handles,
        fontsize=7,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.11),
        ncol=5,
        frameon=False,
    )
    req = result.request
    sr = f"{m.sr:.0%}" if m.sr is not None else "n/a"
    ax.set_title(
        title
        or f"{req.run}: field {req.field}, {METHOD_LABEL.get(req.method, req.method)}, "
        f"seed {req.seed}; sr {m.successes}/{m.trackouts} = {sr}; end {result.ended.reason} "
        f"at {result.ended.t_s:.0f} s",
        fontsize=9,
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return _save(fig, path)
