"""Robot bodies: unicycle discs with bounded speed and turn rate that walls and robots block.

A command (v, omega) is held for a cycle; the world clips v to [-v_max, v_max] and omega to the
turn-rate bound and integrates it every physics step (with instant turning the cycle's whole
turn omega * cycle_s is applied at the start of the cycle):
theta += omega dt, then the disc moves v dt along the mid-step heading.

Contacts (never ignored, design §4): a disc that would cross a wall is stopped at the wall (it slides
along it) and a wall collision is recorded; a disc that would overlap another moves as far as it can along its path (time of
impact) and slides along the contact tangent with the rest of its motion (sliding contact, no
friction, no push), and the pair's collision is recorded. Positions before a step never overlap
and every move keeps them apart, so the result never overlaps either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

_PASSES = 3  # rounds of moves for discs blocked by a disc that moves later in the same step
_SKIN_M = 1e-9  # contact distance margin (m): rounding never makes an overlap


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

    def contact_free(self, horizon_s: float, speed_m_s: float | None = None) -> bool:
        """True if no moving robot can touch a wall or another robot within ``horizon_s``, at
        the commanded speeds, or each at ``speed_m_s`` if given. The answer only turns False as
        the reaches grow, so True at ``v_max_m_s`` means True for any commands: a check that can
        be made before they come (``World.prepare``)."""
        reach = (
            np.abs(self.v) * horizon_s
            if speed_m_s is None
            else np.full(len(self.z), abs(speed_m_s) * horizon_s)
        )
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
            new = self._resolve(old, new)
        self.velocity = (new - old) / dt_s
        self.z = new

    def _resolve(self, old: np.ndarray, new: np.ndarray) -> np.ndarray:
        """Move every disc towards ``new`` without ever overlapping another; contacts slide.

        Discs that cannot meet anyone this step (prefilter on the swept reach) move at once.
        The others move one after the other against the others' current positions: each goes
        as far as it can along its path (time of impact), then the rest of its motion is
        projected onto the contact tangent and it slides as far as that allows (a second time
        of impact); a disc blocked this way tries again after the others have moved (up to
        ``_PASSES`` passes), so a follower keeps up with a leader moving away. Every contact is
        recorded. Each move starts and ends at non-overlapping positions, so none ever overlaps.
        """
        disp = new - old
        reach = np.abs(disp)
        # Only moving discs can meet anyone: the gaps of their rows alone (a crowd at rest
        # costs nothing), the same values as the whole matrix's rows.
        moving = np.flatnonzero(reach > 0.0)
        gap = np.abs(old[moving, None] - old[None, :]) - (reach[moving, None] + reach[None, :])
        gap[np.arange(len(moving)), moving] = np.inf
        rows = np.flatnonzero((gap <= 2.0 * self.radius_m).any(axis=1))
        near = moving[rows]
        if len(near) == 0:
            return new
        z = new.copy()
        z[near] = old[near]
        rest = {int(i): complex(disp[i]) for i in near}
        # Who disc i can touch this step: no disc travels farther than its reach within it
        # (a slide is never longer than the motion it replaces), so one farther than both
        # reaches and two radii at the start stays out of touch (1e-6 m: rounding slack).
        within = gap[rows] <= 2.0 * self.radius_m + 1e-6
        cands = {int(i): np.flatnonzero(w).tolist() for i, w in zip(near, within, strict=True)}
        for _ in range(_PASSES):
            blocked: dict[int, complex] = {}
            for i, d in rest.items():
                left = self._move_one(z, i, d, cands[i])
                if left != 0.0:
                    blocked[i] = left
            if not blocked or blocked == rest:
                break
            rest = blocked
        return z

    def _move_one(self, z: np.ndarray, i: int, d: complex, cands: list[int]) -> complex:
        """Move disc i of ``z`` (in place) by up to ``d``, sliding on contact; returns what is
        left. ``cands``: the discs it can touch (in index order)."""
        for _slide in range(2):
            t, j = self._impact(z, i, d, cands)
            z[i] += t * d
            if j < 0:
                return 0.0
            a, b = (i, j) if i < j else (j, i)
            self.contacts.pairs.setdefault((a, b), complex((z[i] + z[j]) / 2))
            left = (1.0 - t) * d
            # Slide: keep the part of the remaining motion along the contact tangent.
            normal = (z[i] - z[j]) / abs(z[i] - z[j])
            along = (left * normal.conjugate()).real
            if along >= 0.0:  # moving away already: nothing blocks it but later impacts
                d = left
                continue
            tangent = left - along * normal
            target = z[i] + tangent
            x = min(max(target.real, self._lo), self._hi[0])
            y = min(max(target.imag, self._lo), self._hi[1])
            d = complex(x, y) - z[i]
            if abs(d) < 1e-12:
                return left
        return d

    def _impact(self, z: np.ndarray, i: int, d: complex, cands: list[int]) -> tuple[float, int]:
        """(fraction of ``d`` disc i can travel, the disc it touches or -1).

        Only the discs in ``cands`` can be touched this step (``_resolve``), so the exact test
        runs on those alone, in index order, in plain floats: the same IEEE operations as over
        the whole array and the same first minimum, so a crowd's step costs the neighbours.
        """
        a = d.real * d.real + d.imag * d.imag
        if a == 0.0:
            return 0.0, -1
        lim = 2.0 * self.radius_m + _SKIN_M
        zi = complex(z[i])
        best_t, best_j = math.inf, -1
        sqrt_a = math.sqrt(a)
        for j in cands:
            if j == i:
                continue
            rel = zi - complex(z[j])
            c = rel.real * rel.real + rel.imag * rel.imag - lim * lim
            b = 2.0 * (rel.real * d.real + rel.imag * d.imag)
            disc = b * b - 4.0 * a * c
            # Approaching at all (a tangent slide from contact has b = 0 up to rounding).
            if not (b < -1e-9 * sqrt_a and disc >= 0.0):
                continue
            t = 0.0 if c <= 0.0 else (-b - math.sqrt(disc)) / (2.0 * a)  # touching: 0
            if t < best_t:
                best_t, best_j = t, j
        if best_j < 0 or best_t >= 1.0:
            return 1.0, -1
        return max(best_t, 0.0), best_j

    def take_contacts(self) -> Contacts:
        out, self.contacts = self.contacts, Contacts()
        return out
