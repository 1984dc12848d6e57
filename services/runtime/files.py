"""Data files of a secured deployment stay private: modes that follow the process's umask.

``cpt up`` of a secured deployment sets the umask to 077 for itself and every child
(deploy/up.py, ``private_files``): files it creates are 0600, folders 0700. A file or folder that
existed before (an earlier unsecured run) keeps its mode unless tightened: ``follow_umask`` does
that for the SQLite files the services open, and for their folder.
"""

from __future__ import annotations

import os
from pathlib import Path


def current_umask() -> int:
    """The process's umask, read without changing it where Linux tells it (threads may be
    creating files meanwhile), else by setting and restoring it."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def follow_umask(path: Path) -> None:
    """Under a umask that hides everything from group and others, make ``path`` (if it exists),
    SQLite's ``-wal``/``-shm`` beside it and its folder private; otherwise leave them alone."""
    if current_umask() & 0o077 != 0o077:
        return
    path.parent.chmod(0o700)
    for p in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        if p.exists():
            p.chmod(0o600)
