"""Chemical detection with the adaptive threshold of Eq. 8 and a detection margin (design §3.1).

cbar(0) = c(0); cbar(k) = delta*cbar(k-1) + (1-delta)*c(k). A detection at k iff
c(k) > cbar(k-1) + m. k = 0 has no cbar(-1), so it is never a detection. The margin m [ours]
keeps clean-air noise from firing half the time (m = 0 is the paper's literal rule).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)
class Detector:
    delta: float
    margin: float
    cbar: float | None = None  # cbar(k-1); None before the first reading

    def peek(self, c: float) -> bool:
        """Would reading ``c`` be a detection? (No state change.)"""
        return self.cbar is not None and c > self.cbar + self.margin

    def update(self, c: float) -> bool:
        """Take reading c(k): return whether it is a detection, then move cbar to cbar(k)."""
        detected = self.peek(c)
        self.cbar = c if self.cbar is None else self.delta * self.cbar + (1.0 - self.delta) * c
        return detected
