"""The computed airflows on disk: one file per solve, keyed by a hash of everything it depends on.

``frames(spec)`` returns the recorded frames of ``airflow_cfd.solve(spec)``, computing them only
the first time. The key is the SHA-256 of the spec's ``repr`` (field, room, inlets, outlet,
resolution, fan period, spin-up, record length and the solver's version), so a changed setting or
solver never reads a stale flow. Files are ``np.save`` bytes (no timestamps: a recomputation
gives the same file) written to a temporary file in the same directory and renamed into place,
so a reader never sees half a file and two processes computing the same flow at once are harmless.

Directory: ``$CPT_CACHE_DIR/airflow`` if set, else ``$XDG_CACHE_HOME/cpt-vtf/airflow``, else
``~/.cache/cpt-vtf/airflow``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from services.world_sim.airflow_cfd import FlowSpec, solve


def cache_dir() -> Path:
    root = os.environ.get("CPT_CACHE_DIR")
    if root:
        return Path(root) / "airflow"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "cpt-vtf" / "airflow"


def key(spec: FlowSpec) -> str:
    return hashlib.sha256(repr(spec).encode()).hexdigest()


def path_for(spec: FlowSpec) -> Path:
    return cache_dir() / f"{spec.field}-{key(spec)[:24]}.npy"


def write_atomic(path: Path, frames: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)  # mkstemp makes it private; the cache is shared like any cache
        with os.fdopen(fd, "wb") as f:
            np.save(f, frames, allow_pickle=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def frames(spec: FlowSpec) -> np.ndarray:
    """The spec's recorded frames, from the cache or computed (and cached) now."""
    path = path_for(spec)
    nx, ny = spec.shape
    expected = (spec.record_frames, 2, nx + 1, ny + 1)
    if path.exists():
        data: np.ndarray = np.load(path, allow_pickle=False)
        if data.shape == expected and data.dtype == np.float32:
            return data
    data = solve(spec)
    write_atomic(path, data)
    return data
