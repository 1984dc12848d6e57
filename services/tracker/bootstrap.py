"""Bootstrap confidence intervals over runs (design §5); the paired differences between cells that
experiments compute are ``services/experiments/paired.py``, on the same generators.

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


def percentiles(samples: np.ndarray) -> tuple[float, float] | None:
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return None
    tail = (1.0 - CI_LEVEL) / 2.0 * 100.0
    lo, hi = np.percentile(finite, [tail, 100.0 - tail])
    return float(lo), float(hi)


def draw(n: int, rng: np.random.Generator, n_boot: int) -> np.ndarray:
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
    idx = draw(num.size, rng, n_boot)
    tot = den[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(tot > 0, num[idx].sum(axis=1) / np.where(tot > 0, tot, 1.0), np.nan)
    return percentiles(ratios)


def mean_ci(
    values: Sequence[float], rng: np.random.Generator, n_boot: int = N_BOOT
) -> tuple[float, float] | None:
    """CI of the mean of per-run values (cys, rdo), resampling runs."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return None
    return percentiles(arr[draw(arr.size, rng, n_boot)].mean(axis=1))
