"""The share of the CPU the hypervisor took from this VM (``steal`` in /proc/stat) over a stretch.

A VM's cores are shared with other guests: on this machine the hypervisor took 9-16 % of the CPU
time during some benchmark runs and almost none in others, which moves every figure (wall and CPU
alike) by tens of per cent between runs of the same code. The benches print it beside the load.
"""

from __future__ import annotations

from pathlib import Path


def _ticks() -> tuple[int, int]:
    """(all ticks, stolen ticks) summed over the CPUs since boot."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    values = [int(v) for v in fields[:8]]  # user nice system idle iowait irq softirq steal
    return sum(values), values[7]


class Steal:
    """``with Steal() as s: ...`` then ``s.percent``: stolen share of the CPU time inside."""

    def __enter__(self) -> Steal:
        self._t0 = _ticks()
        self.percent = 0.0
        return self

    def __exit__(self, *exc: object) -> None:
        (t0, s0), (t1, s1) = self._t0, _ticks()
        self.percent = 100.0 * (s1 - s0) / max(t1 - t0, 1)
