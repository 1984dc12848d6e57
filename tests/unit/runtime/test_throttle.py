"""Rate-limited log lines (services/runtime/throttle.py): one line per source per interval, each
standing for the events since the previous one, so nothing is lost from the counts."""

from __future__ import annotations

from services.runtime.throttle import Throttle


def test_one_line_per_source_per_interval_with_exact_counts() -> None:
    t = Throttle(interval_s=10.0)
    lines = []
    for i in range(400_000):  # a flood of 400,000 refused commands over 40 s
        now = i * 1e-4
        n = t.admit("wrong_cycle", now)
        if n is not None:
            lines.append(n)
    assert len(lines) == 4  # at 0, 10, 20, 30 s
    assert lines[0] == 1
    assert sum(lines) + t._pending["wrong_cycle"] == 400_000
    assert t.admit("bad_bytes", 39.0) == 1  # another source has its own budget


def test_sources_are_bounded() -> None:
    t = Throttle(interval_s=1.0)
    for i in range(10_000):
        t.admit(("key", i), float(i) * 1e-6)
    assert len(t._last) <= 4096
