"""Robot bodies: unicycle discs with bounded speed and turn rate that walls and robots block.

A command (v, omega) is held for a cycle; the world clips v to [-v_max, v_max] and omega to the
turn-rate bound and integrates it every physics step (with instant turning the cycle's whole
turn omega * cycle_s is applied at the start of the cycle):
theta += omega dt, then the disc moves v dt along the mid-step heading.

Contacts (never ignored, SPEC 4): a disc that would cross a wall is stopped at the wall (it slides
along it) and a wall collision is recorded; discs that would overlap keep their previous position
for that step (they block each other), iterated until no pair overlaps, and the pair's collision is
recorded. Positions before a step never overlap, so the result never does either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Contacts:
    """Contacts of one cycle: robot pairs (i < j, indices) and wall hits, with a place each."""

    pairs: dict[tuple[int, int], complex] = field(default_factory=dict)
    walls: dict[int, complex] = field(default_factory=dict)


class Bodies:
    def __init__(
        self,
        z: np.ndarray,
        theta: np.ndarray,
        *,
        radius_m: float,
        arena_m: tuple[float, float],
        v_max_m_s: float,
        turn_rate_rad_s: float,
        cycle_s: float = 0.5,
    ) -> None:
        self.z = np.asarray(z, dtype=np.complex128).copy()
        self.theta = np.asarray(theta, dtype=float).copy()
        self.radius_m = radius_m
        self._lo = radius_m
        self._hi = (arena_m[0] - radius_m, arena_m[1] - radius_m)
        self.v_max_m_s = v_max_m_s
        self.turn_rate_rad_s = turn_rate_rad_s
        self.cycle_s = cycle_s
        n = len(self.z)
        self.v = np.zeros(n)
        self.omega = np.zeros(n)
        self.velocity = np.zeros(n, dtype=np.complex128)  # actual velocity of the last step
        self.contacts = Contacts()

    def __len__(self) -> int:
        return len(self.z)

    def command(self, index: int, v_m_s: float, omega_rad_s: float) -> None:
        self.v[index] = min(max(v_m_s, -self.v_max_m_s), self.v_max_m_s)
        w = self.turn_rate_rad_s
        if math.isinf(w):
            # Instant turning (the paper's "ideal rotating", Section 5.2): the whole turn of the
            # cycle happens at its start, then the disc drives straight along the new heading.
            self.theta[index] = math.remainder(
                self.theta[index] + omega_rad_s * self.cycle_s, math.tau
            )
            self.omega[index] = 0.0
        else:
            self.omega[index] = min(max(omega_rad_s, -w), w)

    def remove(self, index: int) -> None:
        for name in ("z", "theta", "v", "omega", "velocity"):
            setattr(self, name, np.delete(getattr(self, name), index))

    def contact_free(self, horizon_s: float) -> bool:
        """True if no moving robot can touch a wall or another robot within ``horizon_s``."""
        reach = np.abs(self.v) * horizon_s
        if not reach.any():
            return True
        x, y = self.z.real, self.z.imag
        if (
            (x - self._lo <= reach).any()
            or (self._hi[0] - x <= reach).any()
            or (y - self._lo <= reach).any()
            or (self._hi[1] - y <= reach).any()
        ):
            return False
        if len(self.z) < 2:
            return True
        d = np.abs(self.z[:, None] - self.z[None, :]) - (reach[:, None] + reach[None, :])
        np.fill_diagonal(d, np.inf)
        return bool(d.min() > 2.0 * self.radius_m)

    def free_trajectory(self, dt_s: float, steps: int) -> np.ndarray:
        """Move ``steps`` physics steps at once (caller checked ``contact_free``).

        Returns the positions after each step, shape (steps, n); the same integration as ``step``.
        """
        j = np.arange(steps)[:, None]
        mid = self.theta + self.omega * dt_s * (j + 0.5)
        heading = np.exp(1j * mid)
        traj: np.ndarray = self.z + np.cumsum((self.v * dt_s) * heading, axis=0)
        self.velocity = self.v * heading[-1]
        self.theta = np.angle(np.exp(1j * (self.theta + self.omega * dt_s * steps)))
        self.z = traj[-1].copy()
        return traj

    def step(self, dt_s: float) -> None:
        """One physics step of every robot; contacts are added to ``self.contacts``."""
        half = 0.5 * self.omega * dt_s
        mid = self.theta + half
        self.theta = np.angle(np.exp(1j * (mid + half)))
        if not self.v.any():
            self.velocity[:] = 0.0
            return
        old = self.z
        new = old + (self.v * dt_s) * np.exp(1j * mid)
        x = np.minimum(np.maximum(new.real, self._lo), self._hi[0])
        y = np.minimum(np.maximum(new.imag, self._lo), self._hi[1])
        hit = (x != new.real) | (y != new.imag)
        if hit.any():
            new = x + 1j * y
            for i in np.flatnonzero(hit):
                self.contacts.walls.setdefault(int(i), complex(new[i]))
        if len(new) > 1:
            new = self._block(old, new)
        self.velocity = (new - old) / dt_s
        self.z = new

    def _block(self, old: np.ndarray, new: np.ndarray) -> np.ndarray:
        moved = new != old
        limit = (2.0 * self.radius_m) ** 2
        while True:
            cand = np.flatnonzero(moved)
            if len(cand) == 0:
                return new
            # Only pairs with a mover can newly overlap.
            d = new[cand][:, None] - new[None, :]
            d2 = d.real * d.real + d.imag * d.imag
            d2[np.arange(len(cand)), cand] = np.inf
            ia, jb = np.nonzero(d2 < limit)
            if len(ia) == 0:
                return new
            a, b = cand[ia], jb
            for i, j in zip(a.tolist(), b.tolist(), strict=True):
                key = (min(i, j), max(i, j))
                self.contacts.pairs.setdefault(key, complex((new[i] + new[j]) / 2))
            stop = np.unique(np.concatenate([a, b]))
            new = new.copy()
            new[stop] = old[stop]
            moved[stop] = False

    def take_contacts(self) -> Contacts:
        out, self.contacts = self.contacts, Contacts()
        return out
