"""On-board sensors (design §4): the slow metal-oxide gas sensor and the anemometer.

Gas sensor: an asymmetric first-order lag on the true concentration, GADEN-style (plume-models.md
2.1): y += (c - y) (1 - exp(-dt / tau)), tau = tau_rise while c > y, tau_decay otherwise, updated
every physics step. It is read through a 10-bit ADC: counts = clip(round(baseline + gain * y +
noise), 0, 1023), noise ~ N(0, adc_noise_counts^2) added before quantisation. The reading is
reported as a float number of counts. The default noise std is exactly 1 count: the robot agent's
default detection margin (design §3.1, 4 counts) is four clean-air sigmas on that basis.

Anemometer: wind relative to the moving robot, relative = wind - robot velocity (world frame,
design §3.2), with Gaussian noise on its direction (rad) and its speed (m/s), read every cycle.

Every robot's sensors draw from their own generator (``robot_streams``: children of the world's
gas or anemometer stream, one per robot index), so robot i's noise does not depend on how many
robots the run has.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

from services.world_sim.params import WorldParams

ADC_MAX_COUNTS = 1023  # 10 bits
D = TypeVar("D")


def robot_streams(seq: np.random.SeedSequence, n: int) -> list[np.random.Generator]:
    """One generator per robot, spawned from ``seq``: child i is the same whatever ``n``."""
    return [np.random.default_rng(child) for child in seq.spawn(n)]


class RobotNoise(Generic[D]):
    """Each robot's generator, and the next reading's draws if they were made ahead of it.

    The world service draws a cycle's sensor noise while the robots think (``World.prepare``),
    so the step after their commands has less to do. Each generator draws the same numbers in
    the same order either way: the results do not change.
    """

    def __init__(self, rngs: list[np.random.Generator], draw: Callable[[np.random.Generator], D]):
        self._rngs = list(rngs)
        self._draw = draw
        self._next: list[D] | None = None

    def __len__(self) -> int:
        return len(self._rngs)

    def ahead(self) -> None:
        """Draw the next reading's noise now (once: again before it is taken does nothing)."""
        if self._next is None:
            self._next = [self._draw(g) for g in self._rngs]

    def take(self) -> list[D]:
        """The reading's draws, one per robot: those drawn ahead, else drawn now."""
        drawn = self._next if self._next is not None else [self._draw(g) for g in self._rngs]
        self._next = None
        return drawn

    def remove(self, index: int) -> None:
        del self._rngs[index]
        if self._next is not None:
            del self._next[index]


class GasSensors:
    """The gas sensors of all robots of a run (one lag state each)."""

    def __init__(self, p: WorldParams, rngs: list[np.random.Generator]) -> None:
        self.noise = RobotNoise(rngs, lambda g: g.standard_normal())
        n = len(self.noise)
        self._a_rise = 1.0 - math.exp(-p.dt_s / p.tau_rise_s)
        self._a_decay = 1.0 - math.exp(-p.dt_s / p.tau_decay_s)
        self._base = p.adc_baseline_counts
        self._gain = p.adc_gain_counts_per_ppm
        self._noise = p.adc_noise_counts
        self.state_ppm = np.zeros(n)  # the sensor's lagged concentration

    def update(self, conc_ppm: np.ndarray) -> None:
        """One physics step with the true concentration ``conc_ppm`` at each sensor."""
        y = self.state_ppm
        y += (conc_ppm - y) * np.where(conc_ppm > y, self._a_rise, self._a_decay)

    def update_many(self, conc_ppm: np.ndarray) -> None:
        """Consecutive physics steps, one row of ``conc_ppm`` (steps, n) each."""
        if len(self.state_ppm) > 16:
            for row in conc_ppm:
                self.update(row)
            return
        # A few robots: plain floats beat numpy's per-call cost; the same arithmetic as update().
        ys = self.state_ppm.tolist()
        rise, decay = self._a_rise, self._a_decay
        for row in conc_ppm.tolist():
            ys = [y + (c - y) * (rise if c > y else decay) for y, c in zip(ys, row, strict=True)]
        self.state_ppm[:] = ys

    def read(self) -> np.ndarray:
        """ADC counts (float) of every sensor now."""
        y = self.state_ppm
        draws = np.array(self.noise.take())
        analog = self._base + self._gain * y + self._noise * draws
        counts: np.ndarray = np.clip(np.round(analog), 0.0, ADC_MAX_COUNTS)
        return counts

    def remove(self, index: int) -> None:
        self.state_ppm = np.delete(self.state_ppm, index)
        self.noise.remove(index)


class Anemometers:
    def __init__(self, p: WorldParams, rngs: list[np.random.Generator]) -> None:
        self.noise = RobotNoise(rngs, lambda g: g.standard_normal(2))
        self._dir = math.radians(p.anemo_dir_noise_deg)
        self._speed = p.anemo_speed_noise_m_s

    def read(self, wind: np.ndarray, robot_vel: np.ndarray) -> np.ndarray:
        """Measured relative wind (complex u + iv, m/s) for true ``wind`` and robot velocities."""
        rel = wind - robot_vel
        noise = np.array(self.noise.take()).T.reshape(2, len(rel))
        speed = np.maximum(np.abs(rel) + self._speed * noise[0], 0.0)
        angle = np.angle(rel) + self._dir * noise[1]
        out: np.ndarray = speed * np.exp(1j * angle)
        return out

    def remove(self, index: int) -> None:
        self.noise.remove(index)
