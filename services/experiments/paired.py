"""Paired bootstrap differences between two cells over the seeds they share (design §5).

Paired differences between two methods resample the *seeds* they share, so the common part of
the noise (the same world) cancels: run i of A and run i of B share their world. The generators
are the tracker's (``services/tracker/bootstrap.py``), so a summary is reproducible bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from services.tracker.bootstrap import N_BOOT, bootstrap_rng, draw, percentiles
from services.tracker.metrics import RunMetrics, cell_salt


def paired_ratio_difference(
    num_a: Sequence[float],
    den_a: Sequence[float],
    num_b: Sequence[float],
    den_b: Sequence[float],
    rng: np.random.Generator,
    n_boot: int = N_BOOT,
) -> dict[str, float | None]:
    """Pooled ratio of A minus that of B, resampling the shared seeds (index i pairs run i of each).

    Returns the point difference, its CI and ``p_le_0``: the share of resamples in which A did not
    beat B (a one-sided bootstrap p-value for "A > B").
    """
    na, da = np.asarray(num_a, dtype=float), np.asarray(den_a, dtype=float)
    nb, db = np.asarray(num_b, dtype=float), np.asarray(den_b, dtype=float)
    if not (na.size == da.size == nb.size == db.size):
        raise ValueError("paired samples must have the same length (one entry per shared seed)")
    empty: dict[str, float | None] = {
        "diff": None,
        "ci95_lo": None,
        "ci95_hi": None,
        "p_le_0": None,
    }
    if na.size == 0 or da.sum() <= 0 or db.sum() <= 0:
        return empty
    diff = float(na.sum() / da.sum() - nb.sum() / db.sum())
    idx = draw(na.size, rng, n_boot)
    ta, tb = da[idx].sum(axis=1), db[idx].sum(axis=1)
    ok = (ta > 0) & (tb > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = na[idx].sum(axis=1) / np.where(ok, ta, 1.0) - nb[idx].sum(axis=1) / np.where(
            ok, tb, 1.0
        )
    d = d[ok]
    ci = percentiles(d)
    if ci is None:
        return empty | {"diff": diff}
    return {"diff": diff, "ci95_lo": ci[0], "ci95_hi": ci[1], "p_le_0": float(np.mean(d <= 0.0))}


def paired_mean_difference(
    a: Sequence[float | None],
    b: Sequence[float | None],
    rng: np.random.Generator,
    n_boot: int = N_BOOT,
) -> dict[str, float | None]:
    """Mean of per-seed differences a_i - b_i over seeds where both have a value (cys)."""
    pairs = [(x, y) for x, y in zip(a, b, strict=True) if x is not None and y is not None]
    empty: dict[str, float | None] = {
        "diff": None,
        "ci95_lo": None,
        "ci95_hi": None,
        "p_le_0": None,
    }
    if not pairs:
        return empty
    d = np.array([x - y for x, y in pairs], dtype=float)
    boots = d[draw(d.size, rng, n_boot)].mean(axis=1)
    ci = percentiles(boots)
    assert ci is not None
    return {
        "diff": float(d.mean()),
        "ci95_lo": ci[0],
        "ci95_hi": ci[1],
        "p_le_0": float(np.mean(boots <= 0.0)),
    }


def paired_difference(
    field: str,
    method_a: str,
    runs_a: Sequence[RunMetrics],
    method_b: str,
    runs_b: Sequence[RunMetrics],
    *,
    seed: int = 0,
) -> dict[str, object]:
    """sr and cys of A minus B in one field, bootstrapped over the seeds both cells ran.

    Common seeds make run i of A and run i of B share their world, so the difference of pooled sr
    over resampled seeds is much tighter than two overlapping intervals suggest (design §5).
    """
    by_a = {m.seed: m for m in runs_a}
    by_b = {m.seed: m for m in runs_b}
    seeds = sorted(by_a.keys() & by_b.keys())
    a = [by_a[s] for s in seeds]
    b = [by_b[s] for s in seeds]
    salt = (*cell_salt(field, method_a), *cell_salt(field, method_b))
    sr = paired_ratio_difference(
        [m.successes for m in a],
        [m.trackouts for m in a],
        [m.successes for m in b],
        [m.trackouts for m in b],
        bootstrap_rng(seed, 2, *salt),
    )
    cys = paired_mean_difference(
        [m.cys for m in a], [m.cys for m in b], bootstrap_rng(seed, 3, *salt)
    )
    return {"field": field, "a": method_a, "b": method_b, "seeds": len(seeds), "sr": sr, "cys": cys}
