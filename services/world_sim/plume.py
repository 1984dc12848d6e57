"""The ethanol plume: a vectorised filament (puff) model after Farrell et al. 2002 (design §4).

Per physics step dt (pompy's model, with its dispersion flaw fixed):
- release: N ~ Poisson(rate * dt) new puffs at the source, radius r0;
- advection by the local wind plus relative dispersion: z += u(z) dt + sigma sqrt(dt) n, n ~ N(0, I2),
  so the centre's random-walk variance grows as sigma^2 t whatever dt is (pompy scales n by dt);
- growth: r^2 += gamma dt, i.e. r^2 = r0^2 + gamma t (Farrell's second growth model);
- removal: puffs that leave the arena (walls and openings are outlets) are deleted.
Concentration at the sensing plane (the source height) is a sum of isotropic 3-D Gaussians,
C(x) = sum_i Q / ((2 pi)^1.5 r_i^3) exp(-|x - x_i|^2 / (2 r_i^2)), in ppm.

Puffs live in preallocated arrays (positions complex x + iy) so a step allocates little.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from services.world_sim.physics_kernels import COMPILED, puff_radii_sq, sensor_exponents

_DRAW_BLOCK = 256  # steps of release counts drawn at a time
_KERNEL_CUT = -25.0  # exponent below which a Gaussian puff's contribution is taken as 0
_NORMAL_BLOCK = 1 << 16  # random-walk normals drawn at a time (one call instead of one a step)


class Wind(Protocol):
    dt_s: float

    def velocity(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray: ...


class Plume:
    def __init__(
        self,
        source: complex,
        wind: Wind,
        rng: np.random.Generator,
        *,
        arena_m: tuple[float, float],
        release_rate_hz: float,
        r0_m: float,
        growth_m2_s: float,
        sigma_m_sqrt_s: float,
        amount_ppm_m3: float,
        max_puffs: int,
    ) -> None:
        self.source = source
        self.wind = wind
        self._rng = rng
        self._half = (arena_m[0] / 2.0, arena_m[1] / 2.0)
        self._rate = release_rate_hz
        self._r0_sq = r0_m * r0_m
        self._growth = growth_m2_s
        self._sigma = sigma_m_sqrt_s
        self._amp = amount_ppm_m3 / (2.0 * math.pi) ** 1.5
        self.max_puffs = max_puffs
        cap = 1024
        self._z = np.zeros(cap, dtype=np.complex128)
        # r^2 = r0^2 + gamma (t - t_birth) is kept as c = r^2 - gamma t, so growing every puff
        # costs nothing per step: r^2 = c + gamma t whenever a concentration is needed.
        self._c = np.zeros(cap)
        self.t_s = 0.0  # the plume's own clock
        self.n = 0
        self.released = 0
        self.removed = 0
        self._births = np.zeros(0, dtype=np.int64)
        self._bi = 0
        self._normals = np.zeros(0)
        self._ni = 0
        # Snapshots of the puffs after each step of a cycle, so that the concentration at the
        # sensors for all the cycle's steps is one batch of array operations (``record``).
        self._rec_z = np.zeros((0, 0), dtype=np.complex128)
        self._rec_t: list[float] = []
        self._rec_start = 0
        self._rec_n: list[int] = []
        # (r2, amp) of the recording so far (``recorded_radii``); None once a row is added
        self._rec_radii: tuple[np.ndarray, np.ndarray] | None = None

    # -- state views -----------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        return self._z[: self.n]

    @property
    def radii_sq(self) -> np.ndarray:
        out: np.ndarray = self._c[: self.n] + self._growth * self.t_s
        return out

    @property
    def amplitude_ppm_m3(self) -> float:
        """Q / (2 pi)^1.5: a puff of radius r contributes this / r^3 at its centre."""
        return float(self._amp)

    def add_puffs(self, z: np.ndarray, r2: np.ndarray) -> None:
        """Place puffs directly (tests and warm starts)."""
        k = len(z)
        self._reserve(self.n + k)
        self._z[self.n : self.n + k] = z
        self._c[self.n : self.n + k] = r2 - self._growth * self.t_s
        self.n += k
        self.released += k

    def _reserve(self, need: int) -> None:
        if need > len(self._z):
            cap = max(need, 2 * len(self._z))
            self._z = np.concatenate([self._z, np.zeros(cap - len(self._z), dtype=np.complex128)])
            self._c = np.concatenate([self._c, np.zeros(cap - len(self._c))])

    # -- dynamics --------------------------------------------------------------------------
    def step(self, prune: bool = True) -> None:
        """Advance one physics step of the wind's dt; ``prune``: remove puffs outside the arena.

        The world calls ``prune()`` itself once per control cycle, at its start (a puff that
        crossed a wall counts for at most the rest of that cycle) and steps with
        ``prune=False``; within a cycle puffs are then only appended, which the recording uses.
        """
        dt = self.wind.dt_s
        self.t_s += dt
        n = self.n
        if n:
            z = self._z[:n]
            if self._ni + 2 * n > len(self._normals):
                # Drawn ahead and pre-scaled to the step's displacement std sigma sqrt(dt).
                self._normals = self._rng.standard_normal(max(_NORMAL_BLOCK, 2 * n))
                self._normals *= self._sigma * math.sqrt(dt)
                self._ni = 0
            noise = self._normals[self._ni : self._ni + 2 * n].view(np.complex128)
            self._ni += 2 * n
            z += self.wind.velocity(z, dt)
            z += noise
            if prune:
                n = self.prune()
        if self._bi >= len(self._births):
            self._births = self._rng.poisson(self._rate * dt, _DRAW_BLOCK)
            self._bi = 0
        k = int(self._births[self._bi])
        self._bi += 1
        k = min(k, self.max_puffs - n)
        if k > 0:
            self._reserve(n + k)
            self._z[n : n + k] = self.source
            self._c[n : n + k] = self._r0_sq - self._growth * self.t_s
            self.n = n + k
            self.released += k

    def prune(self) -> int:
        """Remove the puffs outside the arena; return how many are left."""
        n = self.n
        z = self._z[:n]
        out = (np.abs(z.real - self._half[0]) > self._half[0]) | (
            np.abs(z.imag - self._half[1]) > self._half[1]
        )
        if out.any():
            keep = ~out
            m = int(keep.sum())
            self._z[:m] = z[keep]
            self._c[:m] = self._c[:n][keep]
            self.removed += n - m
            self.n = m
        return self.n

    # -- readings --------------------------------------------------------------------------
    def concentration(self, zq: np.ndarray) -> np.ndarray:
        """Concentration (ppm) at positions ``zq`` (complex, m)."""
        n = self.n
        if n == 0:
            return np.zeros(zq.shape)
        z = self._z[:n]
        r2 = self.radii_sq
        d = zq[:, None] - z[None, :]
        d2 = d.real * d.real + d.imag * d.imag
        w = np.exp(d2 * (-0.5 / r2))
        amp = self._amp / (r2 * np.sqrt(r2))
        out: np.ndarray = w @ amp
        return out

    def begin_record(self, steps: int) -> None:
        """Start recording the puffs after each of the next ``steps`` steps."""
        cap = max(len(self._z), 1)
        if self._rec_z.shape[0] < steps or self._rec_z.shape[1] < cap:
            self._rec_z = np.zeros((steps, cap), dtype=np.complex128)
        self._rec_n = []
        self._rec_t = []
        self._rec_radii = None
        self._rec_start = self.removed  # no puff may be removed while recording

    def record(self) -> None:
        """Snapshot the puffs now (after a step) as the next recorded row."""
        row, n = len(self._rec_n), self.n
        if n > self._rec_z.shape[1]:
            grow = max(n, 2 * self._rec_z.shape[1])
            rows = self._rec_z.shape[0]
            self._rec_z = np.concatenate(
                [self._rec_z, np.zeros((rows, grow - self._rec_z.shape[1]), dtype=np.complex128)],
                axis=1,
            )
        self._rec_z[row, :n] = self._z[:n]
        self._rec_n.append(n)
        self._rec_t.append(self.t_s)
        self._rec_radii = None

    def recorded_concentration(self, zq: np.ndarray) -> np.ndarray:
        """Concentration (ppm), shape (steps, m), at ``zq[s]`` among the puffs of recorded step s.

        Puffs are only appended during a recording, so one c array serves every row; the puffs
        born after row s get an infinite radius there (zero amplitude). The exponents
        -|zq - z|^2 / (2 r^2) come from one compiled loop (physics_kernels.py), bit for bit
        those of ``recorded_concentration_reference``; the exp and the sums stay numpy's.
        """
        if not COMPILED:  # pragma: no cover - numba is a dependency
            return self.recorded_concentration_reference(zq)
        rows = len(self._rec_n)
        width = max(self._rec_n, default=0)
        if width == 0:
            return np.zeros(zq.shape)
        if self.removed != self._rec_start:
            raise RuntimeError("puffs were pruned while recording: the rows would not line up")
        r2, amp = self.recorded_radii()
        expo = np.empty((rows, zq.shape[1], width))
        sensor_exponents(zq, self._rec_z[:rows, :width], r2, expo)
        # Most sensor-puff pairs are many radii apart: exp() only where the kernel is above
        # e^-25 (below 1e-7 ppm for any puff of this model), zero elsewhere.
        w = np.zeros(expo.shape)
        np.exp(expo, out=w, where=expo > _KERNEL_CUT)
        out: np.ndarray = np.matmul(w, amp[:, :, None])[:, :, 0]
        return out

    def recorded_radii(self) -> tuple[np.ndarray, np.ndarray]:
        """The recorded puffs' squared radii r2 (steps, width) and amplitudes amp / r^3: what
        ``recorded_concentration`` needs of the air alone, kept until the next row is recorded.
        The world service computes them while the robots think (``World.prepare``)."""
        if self._rec_radii is None:
            width = max(self._rec_n, default=0)
            r2 = np.empty((len(self._rec_n), width))
            puff_radii_sq(
                self._c[:width], self._growth, np.array(self._rec_t), np.array(self._rec_n), r2
            )
            self._rec_radii = (r2, self._amp / (r2 * np.sqrt(r2)))
        return self._rec_radii

    def recorded_concentration_reference(self, zq: np.ndarray) -> np.ndarray:
        """``recorded_concentration`` in plain numpy: the formulas as array operations, which
        the compiled exponents reproduce bit for bit (the tests compare)."""
        rows = len(self._rec_n)
        width = max(self._rec_n, default=0)
        if width == 0:
            return np.zeros(zq.shape)
        if self.removed != self._rec_start:
            raise RuntimeError("puffs were pruned while recording: the rows would not line up")
        z = self._rec_z[:rows, :width]
        # Puffs are only appended during a recording, so one c array serves every row; the
        # puffs born after row s get an infinite radius there (zero amplitude).
        r2 = self._c[:width] + self._growth * np.array(self._rec_t)[:, None]
        absent = np.arange(width) >= np.array(self._rec_n)[:, None]
        r2[absent] = np.inf
        # Squared distances from the real and imaginary parts apart (the same arithmetic as a
        # complex difference, without its complex temporaries).
        d2 = zq.real[:, :, None] - z.real[:, None, :]
        dy = zq.imag[:, :, None] - z.imag[:, None, :]
        d2 *= d2
        dy *= dy
        d2 += dy
        expo = d2 * (-0.5 / r2)[:, None, :]
        # Most sensor-puff pairs are many radii apart: exp() only where the kernel is above
        # e^-25 (below 1e-7 ppm for any puff of this model), zero elsewhere.
        w = np.zeros(expo.shape)
        np.exp(expo, out=w, where=expo > _KERNEL_CUT)
        amp = self._amp / (r2 * np.sqrt(r2))
        out: np.ndarray = np.matmul(w, amp[:, :, None])[:, :, 0]
        return out

    def concentration_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Concentration on a grid (ny, nx), in row chunks to bound memory."""
        out = np.zeros((len(ys), len(xs)))
        for j, y in enumerate(ys):
            out[j] = self.concentration(xs + 1j * y)
        return out
