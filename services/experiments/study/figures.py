"""The study's own figures (beside each part's Fig. 12-15 style figures from ``figures``).

- ``sweep_lines``: sr against the swept value, one line per method, one panel per field, with the
  bootstrap 95 % interval as error bars (what decides the outcome, at a glance).
- ``paired_forest``: paired sr differences A − B with their 95 % intervals, per field.
- ``bias_bars``: sr of VTF-family Track-Outs by the |bias| they were given (Eq. 5's four values),
  beside BUS and stay: does a large bias pay in this world?
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from services.experiments.figures import FIELD_ORDER, METHOD_COLOUR, METHOD_LABEL, _ordered, _save


def sweep_lines(cells: Sequence[Mapping[str, Any]], path: Path, param: str) -> Path:
    values: list[Any] = []
    for c in cells:
        if c["value"] not in values:
            values.append(c["value"])
    fields = _ordered([c["field"] for c in cells], FIELD_ORDER)
    methods = _ordered([c["method"] for c in cells], list(METHOD_LABEL))
    fig, axes = plt.subplots(
        1, len(fields), figsize=(4.2 * len(fields), 3.6), squeeze=False, sharey=True
    )
    xs = list(range(len(values)))
    for ax, f in zip(axes[0], fields, strict=True):
        for j, m in enumerate(methods):
            pts = [
                next(
                    (c for c in cells if c["field"] == f and c["method"] == m and c["value"] == v),
                    None,
                )
                for v in values
            ]
            x = [
                i + (j - len(methods) / 2) * 0.04
                for i, c in zip(xs, pts, strict=True)
                if c is not None and c["sr"] is not None
            ]
            good = [c for c in pts if c is not None and c["sr"] is not None]
            if not good:
                continue
            y = [c["sr"] for c in good]
            lo = [c["sr"] - (c["sr_ci95"] or [c["sr"]])[0] for c in good]
            hi = [(c["sr_ci95"] or [0, c["sr"]])[1] - c["sr"] for c in good]
            ax.errorbar(
                x,
                y,
                yerr=[lo, hi],
                marker="o",
                ms=4,
                capsize=2,
                lw=1.2,
                color=METHOD_COLOUR.get(m, "#333333"),
                label=METHOD_LABEL.get(m, m),
            )
        ax.set_xticks(xs, [str(v) for v in values])
        ax.set_xlabel(param)
        ax.set_title(f"field {f}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("sr (95 % CI over runs)")
    axes[0][-1].legend(fontsize=7, frameon=False)
    return _save(fig, path)


def paired_forest(
    paired: Sequence[Mapping[str, Any]], keep: Sequence[tuple[str, str]], path: Path
) -> Path:
    fields = _ordered([p["field"] for p in paired], FIELD_ORDER)
    fig, axes = plt.subplots(
        1,
        len(fields),
        figsize=(3.6 * len(fields), 0.35 * len(keep) + 1.2),
        squeeze=False,
        sharey=True,
    )
    labels = [f"{METHOD_LABEL.get(a, a)} − {METHOD_LABEL.get(b, b)}" for a, b in keep]
    for ax, f in zip(axes[0], fields, strict=True):
        for i, (a, b) in enumerate(keep):
            p = next((p for p in paired if p["field"] == f and p["a"] == a and p["b"] == b), None)
            if p is None or p["sr"]["diff"] is None:
                continue
            d, lo, hi = (100 * p["sr"][k] for k in ("diff", "ci95_lo", "ci95_hi"))
            colour = "#2ca02c" if lo > 0 else "#d62728" if hi < 0 else "#555555"
            ax.errorbar([d], [i], xerr=[[d - lo], [hi - d]], fmt="o", color=colour, capsize=2)
        ax.axvline(0.0, color="black", lw=0.8)
        ax.set_yticks(range(len(keep)), labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_title(f"field {f}")
        ax.set_xlabel("Δsr, points (paired, 95 % CI)")
        ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


def bias_bars(
    mechanism: Sequence[Mapping[str, Any]], summary_cells: Sequence[Mapping[str, Any]], path: Path
) -> Path:
    fields = _ordered([m["field"] for m in mechanism], FIELD_ORDER)
    bins = ("13", "39", "64", "90")
    fig, axes = plt.subplots(
        1, len(fields), figsize=(4.0 * len(fields), 3.4), squeeze=False, sharey=True
    )
    for ax, f in zip(axes[0], fields, strict=True):
        learners = [m for m in mechanism if m["field"] == f and m.get("sr_by_abs_bias_deg")]
        width = 0.8 / max(1, len(learners))
        for j, m in enumerate(learners):
            by = m["sr_by_abs_bias_deg"]
            xs = [i + (j - (len(learners) - 1) / 2) * width for i in range(len(bins))]
            ys = [(by.get(b) or {}).get("sr") or 0.0 for b in bins]
            ax.bar(
                xs,
                ys,
                width * 0.9,
                color=METHOD_COLOUR.get(m["method"], "#333333"),
                label=METHOD_LABEL.get(m["method"], m["method"]),
            )
        for ref, style in (("stay", ":"), ("bus", "--")):
            c = next((c for c in summary_cells if c["field"] == f and c["method"] == ref), None)
            if c is not None and c["sr"] is not None:
                ax.axhline(
                    c["sr"],
                    color=METHOD_COLOUR[ref],
                    ls=style,
                    lw=1.2,
                    label=f"{METHOD_LABEL[ref]} sr",
                )
        ax.set_xticks(range(len(bins)), [f"{b}°" for b in bins])
        ax.set_xlabel("|bias| of the Track-Out")
        ax.set_title(f"field {f}")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("sr of Track-Outs with that |bias|")
    axes[0][-1].legend(fontsize=7, frameon=False)
    return _save(fig, path)


def trackout_atlas(
    results: Sequence[Any], field: str, methods: Sequence[str], path: Path, max_runs: int = 10
) -> Path:
    """Every completed Track-Out of a field's first runs, start -> end, green success, red
    failure, one panel per method: where the methods send the robots, and what comes of it."""
    from protocol.base import ARENA_X_M, ARENA_Y_M

    fig, axes = plt.subplots(1, len(methods), figsize=(3.3 * len(methods), 2.8), squeeze=False)
    for ax, method in zip(axes[0], methods, strict=True):
        runs = sorted(
            (r for r in results if r.request.field == field and r.request.method == method),
            key=lambda r: r.request.seed,
        )[:max_runs]
        wins = fails = 0
        for res in runs:
            for rec in res.trackouts:
                if rec.outcome == "cut":
                    continue
                ok = rec.outcome == "success"
                wins, fails = wins + ok, fails + (not ok)
                ax.annotate(
                    "",
                    xy=(rec.end.x, rec.end.y),
                    xytext=(rec.start.x, rec.start.y),
                    arrowprops={
                        "arrowstyle": "-|>",
                        "lw": 0.7,
                        "mutation_scale": 6,
                        "color": "#2ca02c" if ok else "#d62728",
                        "alpha": 0.6,
                    },
                )
        if runs:
            src = runs[0].started.source
            ax.plot(src.x, src.y, marker="*", ms=12, color="gold", mec="black", zorder=5)
        ax.set_xlim(0.0, ARENA_X_M)
        ax.set_ylim(0.0, ARENA_Y_M)
        ax.set_aspect("equal")
        ax.set_title(
            f"{field}: {METHOD_LABEL.get(method, method)} ({wins} won, {fails} lost)", fontsize=8
        )
        ax.tick_params(labelsize=6)
    return _save(fig, path)
