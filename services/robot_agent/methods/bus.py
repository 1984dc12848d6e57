"""BUS (Eq. 1): every cycle of the Track-Out, theta(k) = psi(k) + pi + beta(k) (design §3.4).

The record's bias is the mean of the per-cycle biases, its branch "fixed", and ``sign_flips``
counts how often beta changed sign (the noise of the bearing early in a Track-Out).
"""

from __future__ import annotations

import itertools
import math
from typing import ClassVar

from protocol.methods import BUILTIN_FAMILIES, Family
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending, MethodSetup, Reads, Situation, TrackOutMethod
from services.robot_agent.trackout import bus_bias, bus_heading


class Bus(TrackOutMethod):
    family: ClassVar[Family] = BUILTIN_FAMILIES["bus"]
    reverse: ClassVar[bool] = False  # rBUS (Eq. 9) turns the other way

    def __init__(self, setup: MethodSetup) -> None:
        super().__init__(setup)
        self.biases: list[float] = []  # beta(k) per cycle of the current Track-Out

    def start(self, s: Situation, reads: Reads) -> None:
        self.biases = []

    def heading(self, s: Situation) -> float:
        beta = bus_bias(
            s.psi, s.x, s.y, s.x_l, s.y_l, self.params.bus_bias_rad, reverse=self.reverse
        )
        self.biases.append(beta)
        return bus_heading(s.psi, beta)

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        bias = math.fsum(self.biases) / len(self.biases) if self.biases else 0.0
        signs = [b for b in self.biases if b != 0.0]
        flips = sum(1 for a, b in itertools.pairwise(signs) if (a > 0) != (b > 0))
        return Ending(bias_rad=bias, branch="fixed", sign_flips=flips)
