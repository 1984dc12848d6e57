"""A child's log rotates by size (deploy/supervisor.py, RotatingLog): a flood of output keeps
at most LOG_MAX_BYTES per file and LOG_BACKUPS old files, and split UTF-8 survives."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy import supervisor
from deploy.supervisor import RotatingLog


def test_a_flood_rotates_and_stays_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(supervisor, "LOG_MAX_BYTES", 10_000)
    log = RotatingLog(tmp_path / "world_sim-sim0.log")
    line = b'{"msg": "rejected", "reason": "wrong_cycle"}\n'
    for _ in range(5_000):  # 225 kB of output
        log.feed(line)
    log.close()
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == [
        "world_sim-sim0.log", "world_sim-sim0.log.1", "world_sim-sim0.log.2", "world_sim-sim0.log.3"
    ]  # fmt: skip
    assert all(f.stat().st_size <= 10_000 + len(line) for f in files)


def test_utf8_split_across_reads_is_kept(tmp_path: Path) -> None:
    log = RotatingLog(tmp_path / "x.log")
    data = "psi = 30°, Δk\n".encode()
    for i in range(len(data)):
        log.feed(data[i : i + 1])  # one byte at a time
    log.close()
    assert (tmp_path / "x.log").read_text(encoding="utf-8") == "psi = 30°, Δk\n"
