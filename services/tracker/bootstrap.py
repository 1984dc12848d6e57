"""Bootstrap confidence intervals over runs, and paired bootstrap differences (SPEC 5).

A run is the unit of resampling: Track-Outs within a run are not independent (one VT database,
one plume history), so the intervals resample whole runs with replacement. Paired differences
between two methods resample the *seeds* they share, so the common part of the noise (the same
world) cancels.

The generator is seeded from the campaign's seed on a stream of its own (not a run's streams of
``services.seeding``), so a summary is reproducible bit for bit and both wirings give the same one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

BOOTSTRAP_STREAM = 7  # separate from seeding.WORLD_STREAM / ROBOT_STREAM
N_BOOT = 2000
CI_LEVEL = 0.95


def bootstrap_rng(seed: int, *salt: int) -> np.random.Generator:
    """The generator of one bootstrap, from the campaign seed and a salt naming what is resampled."""
    return np.random.default_rng(np.random.SeedSequence([BOOTSTRAP_STREAM, seed, *salt]))


def _percentiles(samples: np.ndarray) -> tuple[float, float] | None:
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return None
    tail = (1.0 - CI_LEVEL) / 2.0 * 100.0
    lo, hi = np.percentile(finite, [tail, 100.0 - tail])
    return float(lo), float(hi)


def _draw(n: int, rng: np.random.Generator, n_boot: int) -> np.ndarray:
    return rng.integers(0, n, size=(n_boot, n))


def ratio_ci(
    numerators: Sequence[float],
    denominators: Sequence[float],
    rng: np.random.Generator,
    n_boot: int = N_BOOT,
) -> tuple[float, float] | None:
    """CI of sum(num)/sum(den) over runs resampled with replacement (pooled sr, Fig. 12a).

    Resamples whose runs hold no Track-Out at all have no ratio and are dropped.
    """
    num = np.asarray(numerators, dtype=float)
    den = np.asarray(denominators, dtype=float)
    if num.size == 0 or den.sum() <= 0:
        return None
    idx = _draw(num.size, rng, n_boot)
    tot = den[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(tot > 0, num[idx].sum(axis=1) / np.where(tot > 0, tot, 1.0), np.nan)
    return _percentiles(ratios)


def mean_ci(
    values: Sequence[float], rng: np.random.Generator, n_boot: int = N_BOOT
) -> tuple[float, float] | None:
    """CI of the mean of per-run values (cys, rdo), resampling runs."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return None
    return _percentiles(arr[_draw(arr.size, rng, n_boot)].mean(axis=1))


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
    idx = _draw(na.size, rng, n_boot)
    ta, tb = da[idx].sum(axis=1), db[idx].sum(axis=1)
    ok = (ta > 0) & (tb > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = na[idx].sum(axis=1) / np.where(ok, ta, 1.0) - nb[idx].sum(axis=1) / np.where(
            ok, tb, 1.0
        )
    d = d[ok]
    ci = _percentiles(d)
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
    boots = d[_draw(d.size, rng, n_boot)].mean(axis=1)
    ci = _percentiles(boots)
    assert ci is not None
    return {
        "diff": float(d.mean()),
        "ci95_lo": ci[0],
        "ci95_hi": ci[1],
        "p_le_0": float(np.mean(boots <= 0.0)),
    }
