"""Fleet-memory sequences (design §6.2): planning them, learning curves, and differences over them.

A campaign with ``--sequence K`` groups each cell's runs into sequences of K consecutive seeds
(run i of the cell is run i % K of sequence i // K); the runs of a sequence keep their VT
databases from run to run (``RunRequest.memory``). A sequence is the unit of every interval here:
its runs share one memory, so they are not independent, while two sequences are.

- ``sr_by_index``: pooled sr at each position of the sequence, its interval resampling sequences;
  a method that does not learn gives a flat curve (the built-in control).
- ``paired_over_sequences``: pooled sr of A minus B over the sequences they share (same seeds),
  resampling sequences, optionally restricted to some positions (e.g. the late half).
- ``rise``: sr over the late half of the positions minus the early half, and the same for a
  difference of two methods (does A's curve rise more than B's?).
- ``holm``: Holm's step-down adjustment of a family of one-sided p-values.
"""

from __future__ import annotations

import hashlib
from collections import defaultdict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from protocol.messages import RunRequest
from services.tracker.bootstrap import N_BOOT, bootstrap_rng, percentiles
from services.tracker.records import RunResult

SEQUENCE_SALT = 61  # bootstrap stream salt of the sequence statistics (apart from cell salts)


def memory_name(prefix: str, sequence: int) -> str:
    """The fleet memory of sequence ``sequence`` of a cell (a key chunk of at most 64 chars)."""
    name = f"{prefix}-q{sequence:03d}"
    if len(name) <= 64:
        return name
    digest = hashlib.sha256(name.encode()).hexdigest()[:12]
    return f"{prefix[:46]}-{digest}-q{sequence:03d}"


def units(requests: Sequence[RunRequest]) -> list[list[RunRequest]]:
    """What a worker runs at once: a whole sequence (in order), or a single run without memory."""
    out: list[list[RunRequest]] = []
    by_memory: dict[str, list[RunRequest]] = {}
    for req in requests:
        if req.memory is None:
            out.append([req])
            continue
        seq = by_memory.get(req.memory)
        if seq is None:
            seq = by_memory[req.memory] = []
            out.append(seq)
        seq.append(req)
    for seq in by_memory.values():
        seq.sort(key=lambda r: r.memory_index)
    return out


Table = dict[int, dict[int, tuple[int, int]]]  # sequence -> position -> (successes, Track-Outs)


def _sequence_key(r: RunResult) -> int:
    """The seed of the sequence's first run: the same for every cell's sequence of those seeds."""
    return r.request.seed - r.request.memory_index


def table_of(results: Sequence[RunResult]) -> Table:
    """A cell's runs as counts per sequence (keyed by its first seed) and position."""
    out: Table = defaultdict(dict)
    for r in results:
        m = r.metrics()
        out[_sequence_key(r)][r.request.memory_index] = (m.successes, m.trackouts)
    return dict(out)


def table_rows(table: Table) -> list[list[int]]:
    """The counts as summary.json keeps them: [first seed, position, successes, Track-Outs]."""
    return [[k, i, *table[k][i]] for k in sorted(table) for i in sorted(table[k])]


def table_from_rows(rows: Sequence[Sequence[int]]) -> Table:
    out: Table = defaultdict(dict)
    for k, i, succ, total in rows:
        out[int(k)][int(i)] = (int(succ), int(total))
    return dict(out)


def _counts(
    table: Table, keys: Sequence[int], positions: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Per sequence (rows of ``keys``): successes and Track-Outs summed over ``positions``."""
    num = np.array([sum(table[k].get(i, (0, 0))[0] for i in positions) for k in keys], float)
    den = np.array([sum(table[k].get(i, (0, 0))[1] for i in positions) for k in keys], float)
    return num, den


def _ratio(num: np.ndarray, den: np.ndarray, idx: np.ndarray) -> np.ndarray:
    tot = den[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out: np.ndarray = np.where(
            tot > 0, num[idx].sum(axis=1) / np.where(tot > 0, tot, 1.0), np.nan
        )
    return out


def positions_of(table: Table) -> list[int]:
    return sorted({i for per in table.values() for i in per})


def sr_by_index(table: Table, *, seed: int, salt: int) -> list[dict[str, Any]]:
    """Pooled sr at each position of the sequence, with a 95 % interval over sequences."""
    keys = sorted(table)
    out = []
    rng = bootstrap_rng(seed, SEQUENCE_SALT, salt)
    idx = rng.integers(0, len(keys), size=(N_BOOT, len(keys))) if keys else None
    for i in positions_of(table):
        num, den = _counts(table, keys, [i])
        sr = float(num.sum() / den.sum()) if den.sum() > 0 else None
        ci = percentiles(_ratio(num, den, idx)) if idx is not None and den.sum() > 0 else None
        out.append(
            {
                "index": i,
                "sequences": int(sum(1 for k in keys if i in table[k])),
                "successes": int(num.sum()),
                "trackouts": int(den.sum()),
                "sr": sr,
                "sr_ci95": list(ci) if ci is not None else None,
            }
        )
    return out


Stat = Callable[[np.ndarray], np.ndarray]  # resampled sequence indices (n_boot, n) -> values


def _bootstrap(point: float | None, stat: Stat, n: int, rng: np.random.Generator) -> dict[str, Any]:
    empty = {"diff": point, "ci95_lo": None, "ci95_hi": None, "p_le_0": None, "sequences": n}
    if point is None or n == 0:
        return empty
    samples = stat(rng.integers(0, n, size=(N_BOOT, n)))
    samples = samples[np.isfinite(samples)]
    ci = percentiles(samples)
    if ci is None:
        return empty
    # One-sided bootstrap p-value for "> 0", with the +1 that keeps it above 0 (Holm needs it).
    p = (1.0 + float(np.sum(samples <= 0.0))) / (1.0 + samples.size)
    return {"diff": point, "ci95_lo": ci[0], "ci95_hi": ci[1], "p_le_0": p, "sequences": n}


def paired_over_sequences(
    a: Table, b: Table, *, seed: int, salt: int, positions: Sequence[int] | None = None
) -> dict[str, Any]:
    """Pooled sr of A minus B over the sequences both ran (paired by seeds), resampling them."""
    keys = sorted(set(a) & set(b))
    pos = list(positions) if positions is not None else positions_of(a)
    na, da = _counts(a, keys, pos)
    nb, db = _counts(b, keys, pos)
    point = None
    if keys and da.sum() > 0 and db.sum() > 0:
        point = float(na.sum() / da.sum() - nb.sum() / db.sum())
    rng = bootstrap_rng(seed, SEQUENCE_SALT, salt)
    return _bootstrap(point, lambda idx: _ratio(na, da, idx) - _ratio(nb, db, idx), len(keys), rng)


def halves(positions: Sequence[int]) -> tuple[list[int], list[int]]:
    """The early and the late half of a sequence's positions (the middle one goes late)."""
    pos = sorted(positions)
    cut = len(pos) // 2
    return pos[:cut], pos[cut:]


def rise(a: Table, b: Table | None = None, *, seed: int, salt: int) -> dict[str, Any]:
    """sr over the late half minus the early half of A's sequences; with B, that of A minus B's
    (does A's curve rise more than B's, on the same sequences?)."""
    keys = sorted(set(a) & set(b)) if b is not None else sorted(a)
    early, late = halves(positions_of(a))
    ea, eda = _counts(a, keys, early)
    la, lda = _counts(a, keys, late)
    eb, edb = _counts(b, keys, early) if b is not None else (ea, eda)
    lb, ldb = _counts(b, keys, late) if b is not None else (la, lda)

    def stat(idx: np.ndarray) -> np.ndarray:
        d: np.ndarray = _ratio(la, lda, idx) - _ratio(ea, eda, idx)
        if b is not None:
            d = d - (_ratio(lb, ldb, idx) - _ratio(eb, edb, idx))
        return d

    every = np.arange(len(keys))[None, :]
    point = float(stat(every)[0]) if keys and early and late else None
    if point is not None and not np.isfinite(point):
        point = None
    return _bootstrap(point, stat, len(keys), bootstrap_rng(seed, SEQUENCE_SALT, salt))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (monotone, capped at 1), in the input order."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted
