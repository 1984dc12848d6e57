"""Absolute wind from the anemometer's relative reading (design §3.2).

The anemometer reads wind relative to the moving robot: relative = wind - robot velocity, so
absolute = relative + robot velocity. The robot velocity used is the robot's own command of the
previous cycle along its heading (the paper's "theoretical velocity", its Appendix): camera-pose
differences carry about sqrt(2) * 1.5 cm / 0.5 s = 4 cm/s of noise per axis, a quarter of v_max,
while the command is exact up to the world's clipping and collisions. The absolute vectors are
averaged over the last ``n`` samples (4 = 2 s); psi is the direction of the mean vector, i.e. the
direction the wind blows towards (design §2).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field


@dataclass(slots=True)
class WindEstimate:
    n: int = 4
    samples: deque[tuple[float, float]] = field(default_factory=deque)

    def with_sample(self, u_abs: float, v_abs: float) -> tuple[float, float]:
        """Mean (u, v) m/s if this sample were added (no state change)."""
        keep = list(self.samples)[-(self.n - 1) :] if self.n > 1 else []
        keep.append((u_abs, v_abs))
        return (sum(s[0] for s in keep) / len(keep), sum(s[1] for s in keep) / len(keep))

    def add(self, u_abs: float, v_abs: float) -> tuple[float, float]:
        mean = self.with_sample(u_abs, v_abs)
        self.samples.append((u_abs, v_abs))
        while len(self.samples) > self.n:
            self.samples.popleft()
        return mean


def absolute_wind(
    u_rel: float, v_rel: float, v_cmd_m_s: float, heading_rad: float
) -> tuple[float, float]:
    """Relative reading plus the robot's own velocity (design §3.2)."""
    return (u_rel + v_cmd_m_s * math.cos(heading_rad), v_rel + v_cmd_m_s * math.sin(heading_rad))


def direction(u: float, v: float) -> float:
    """psi: the direction the wind blows towards."""
    return math.atan2(v, u)
