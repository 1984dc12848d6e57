"""Log lines for refused input, rate-limited: at most one line per source per interval.

A flood of bad input (measured: 400,000 wrong-cycle commands added 16 MB to the world's log and
slowed its runs 2.2x) must not become a flood of log lines. ``Throttle`` lets the first event of
a source through, then at most one line per ``interval_s``; each line carries how many events of
that source it stands for (``events``), so the counts stay exact while the lines stay few.
Pure: the caller passes the time.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass, field

DEFAULT_INTERVAL_S = 10.0
MAX_SOURCES = 4096  # sources remembered at once; the oldest are forgotten beyond


@dataclass
class Throttle:
    interval_s: float = DEFAULT_INTERVAL_S
    # source -> time of its last line, oldest line first
    _last: OrderedDict[Hashable, float] = field(default_factory=OrderedDict)
    _pending: dict[Hashable, int] = field(default_factory=dict)  # events since that line

    def admit(self, source: Hashable, now_s: float) -> int | None:
        """One event of ``source`` at ``now_s``: the number of events the line written now
        stands for (this one included), or None when no line is due."""
        pending = self._pending.get(source, 0) + 1
        last = self._last.get(source)
        if last is not None and now_s - last < self.interval_s:
            self._pending[source] = pending
            return None
        if last is None and len(self._last) >= MAX_SOURCES:
            oldest, _ = self._last.popitem(last=False)
            self._pending.pop(oldest, None)
        self._last[source] = now_s
        self._last.move_to_end(source)
        self._pending[source] = 0
        return pending
