"""Wind fields M, S and N (SPEC 4) as jets whose air remembers when it left the inlet.

Every field is made of jets: the oscillating fan head (M, S) or the door and window of the
naturally ventilated lab (N). A jet emits, at each physics step, air with a direction and a speed
factor ("emission"); a parcel then travels straight on, so the wind at a point at distance s from
the jet is the emission of the retarded time t - tau(s), with tau the travel time. The jet speed
decays with distance, U(s) = U0 / (1 + s/L), hence tau(s) = (s + s^2 / 2L) / U0. For the fan this
is the garden hose: the plume sweeps, and upwind points back towards the fan.

Emission direction = axis + (scope/2) sin(2 pi t / T + phase) + OU noise (+ a shared OU meander for
N); emission speed factor = 1 + OU gust. The OU processes are exact discretisations (AR(1)),
generated ahead in blocks with ``scipy.signal.lfilter``; lookups only ever read the past.
With several jets (N) the wind is their inverse-distance weighted mean.

Positions and velocities are complex numbers x + iy (m, m/s): one numpy op moves both axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from services.world_sim.layout import Layout
from services.world_sim.params import WorldParams

_BLOCK = 512  # emission steps generated ahead at a time
_MIX_LENGTH_M = 0.5  # inverse-distance weights 1 / (s + this) for several jets


@dataclass(frozen=True)
class JetSpec:
    at: complex  # m
    axis_rad: float
    half_scope_rad: float  # oscillation amplitude (0: no oscillation)
    period_s: float
    phase_rad: float
    dir_sigma_rad: float  # OU direction noise, stationary std
    dir_tau_s: float
    speed_m_s: float  # U0 at the opening
    speed_cv: float  # OU speed noise, std / mean
    speed_tau_s: float
    decay_length_m: float  # 0: no decay

    def travel_time_s(self, s_m: np.ndarray) -> np.ndarray:
        """Travel time of a parcel from the opening to distance ``s_m`` (integral of ds / U)."""
        if self.decay_length_m <= 0.0:
            return s_m / self.speed_m_s
        out: np.ndarray = (s_m + s_m * s_m / (2.0 * self.decay_length_m)) / self.speed_m_s
        return out

    def speed_at(self, s_m: np.ndarray) -> np.ndarray:
        if self.decay_length_m <= 0.0:
            return np.full_like(s_m, self.speed_m_s)
        out: np.ndarray = self.speed_m_s / (1.0 + s_m / self.decay_length_m)
        return out

    def head_angle(self, t_s: float) -> float:
        """The deterministic part of the emitted direction at time ``t_s``."""
        return self.axis_rad + self.half_scope_rad * math.sin(
            2.0 * math.pi * t_s / self.period_s + self.phase_rad
        )


def _ou(
    rng: np.random.Generator, n: int, sigma: float, tau_s: float, dt_s: float, x0: float
) -> np.ndarray:
    """n steps of a stationary OU process (std sigma, time scale tau) continuing from x0."""
    if sigma == 0.0:
        return np.zeros(n)
    a = math.exp(-dt_s / tau_s)
    b = sigma * math.sqrt(1.0 - a * a)
    out, _ = lfilter([b], [1.0, -a], rng.standard_normal(n), zi=[a * x0])
    return np.asarray(out)


class WindField:
    """Wind of a whole field; ``advance()`` one physics step, ``velocity(z)`` anywhere, now."""

    def __init__(
        self,
        jets: list[JetSpec],
        dt_s: float,
        rng: np.random.Generator,
        reach_m: float,
        shared_sigma_rad: float = 0.0,
        shared_tau_s: float = 1.0,
    ) -> None:
        self.jets = jets
        self.dt_s = dt_s
        self._rng = rng
        self._shared = (shared_sigma_rad, shared_tau_s)
        # Oldest air still in the room: the slowest parcel across the room's diagonal.
        self.max_age_s = max(float(j.travel_time_s(np.array([reach_m]))[0]) for j in jets)
        self._keep = math.ceil(self.max_age_s / dt_s) + 2
        self._hist = np.zeros((len(jets), self._keep + 4 * _BLOCK), dtype=np.complex128)
        # _dhist[:, i] = _hist[:, i + 1] - _hist[:, i]: interpolation with one gather less.
        self._dhist = np.zeros_like(self._hist)
        self._filled = 0  # emissions generated so far in _hist (indices < _filled)
        self._offset = 0  # global step number of _hist[:, 0]
        self._ou_state = np.zeros((len(jets), 2))  # direction, speed OU states per jet
        self._shared_state = 0.0
        # Per jet: position, 1/(U0 dt), 1/(2L U0 dt), 1/L (0: no decay), U0.
        self._consts = [
            (
                j.at,
                1.0 / (j.speed_m_s * dt_s),
                (0.5 / j.decay_length_m if j.decay_length_m > 0 else 0.0) / (j.speed_m_s * dt_s),
                1.0 / j.decay_length_m if j.decay_length_m > 0 else 0.0,
                j.speed_m_s,
            )
            for j in jets
        ]
        self.n = 0  # global step number of "now"
        # Pre-fill: the room was already ventilated for max_age before anything starts.
        self.n = -self._keep
        self._offset = self.n
        self._generate(self._keep + 1)

    @property
    def t_s(self) -> float:
        return self.n * self.dt_s

    def _generate(self, count: int) -> None:
        """Append ``count`` emissions (global steps _offset + _filled ...)."""
        if self._filled + count > self._hist.shape[1]:
            # Keep only what a lookup can still reach; shift it to the front.
            drop = max(0, (self.n - self._offset) - self._keep)
            self._hist[:, : self._filled - drop] = self._hist[:, drop : self._filled]
            self._dhist[:, : self._filled - drop] = self._dhist[:, drop : self._filled]
            self._filled -= drop
            self._offset += drop
        steps = self._offset + self._filled + np.arange(count)
        t = steps * self.dt_s
        sig, tau = self._shared
        shared = _ou(self._rng, count, sig, tau, self.dt_s, self._shared_state)
        if count and sig > 0.0:
            self._shared_state = float(shared[-1])
        for j, jet in enumerate(self.jets):
            d = _ou(
                self._rng, count, jet.dir_sigma_rad, jet.dir_tau_s, self.dt_s, self._ou_state[j, 0]
            )
            g = _ou(
                self._rng, count, jet.speed_cv, jet.speed_tau_s, self.dt_s, self._ou_state[j, 1]
            )
            if count:
                self._ou_state[j] = (d[-1], g[-1])
            angle = jet.axis_rad + jet.half_scope_rad * np.sin(
                2.0 * np.pi * t / jet.period_s + jet.phase_rad
            )
            # Gusts cannot reverse the flow: the speed factor stays above 0.1.
            factor = np.maximum(1.0 + g, 0.1)
            self._hist[j, self._filled : self._filled + count] = factor * np.exp(
                1j * (angle + d + shared)
            )
        lo = max(self._filled - 1, 0)
        self._filled += count
        self._dhist[:, lo : self._filled - 1] = np.diff(self._hist[:, lo : self._filled], axis=1)

    def advance(self) -> None:
        self.n += 1
        # Keep one emission beyond "now" so an interpolation at age 0 has its right neighbour.
        if self.n - self._offset + 1 >= self._filled:
            self._generate(_BLOCK)

    def _jet_velocity(self, j: int, z: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """(scale x wind of jet j at z, distance s): U(s) times the emission of tau(s) ago."""
        at, inv, quad, inv_l, u0 = self._consts[j]
        s = np.abs(z - at)
        # Fractional history index of the emission tau(s) ago: tau / dt = s (1 + s/2L) / (U0 dt)
        # (in-place operations: this runs for every puff at every step).
        pos = s * quad
        pos += inv
        pos *= s
        np.subtract(float(self.n - self._offset), pos, out=pos)
        np.maximum(pos, 0.0, out=pos)  # ages beyond the kept past read its oldest
        i0 = pos.astype(np.intp)
        pos -= i0
        out: np.ndarray = self._dhist[j][i0]
        out *= pos
        out += self._hist[j][i0]
        if inv_l > 0.0:
            speed = s * inv_l
            speed += 1.0
            np.divide(scale * u0, speed, out=speed)
            out *= speed
        else:
            out *= scale * u0
        return out, s

    def velocity(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """Wind (u + iv, m/s) at positions ``z`` (complex, m) now, times ``scale``.

        ``scale = dt`` gives the displacement of one step at the cost of no extra operation.
        """
        if len(self.jets) == 1:
            return self._jet_velocity(0, z, scale)[0]
        total = np.zeros(z.shape, dtype=np.complex128)
        wsum = np.zeros(z.shape)
        for j in range(len(self.jets)):
            u, s = self._jet_velocity(j, z, scale)
            w = 1.0 / (s + _MIX_LENGTH_M)
            total += w * u
            wsum += w
        out: np.ndarray = total / wsum
        return out


def build_wind(field: str, layout: Layout, p: WorldParams, rng: np.random.Generator) -> WindField:
    """The wind of field M, S or N in its layout, seeded from ``rng``."""
    reach = math.hypot(layout.x_m, layout.y_m)
    if field in ("M", "S"):
        scope = p.fan_scope_m_deg if field == "M" else p.fan_scope_s_deg
        fans = [
            JetSpec(
                at=complex(*jet.at),
                axis_rad=jet.axis_rad,
                half_scope_rad=math.radians(scope) / 2.0,
                period_s=p.fan_period_s,
                phase_rad=float(rng.uniform(0.0, 2.0 * math.pi)),
                dir_sigma_rad=math.radians(p.fan_dir_noise_deg),
                dir_tau_s=p.fan_dir_noise_tau_s,
                speed_m_s=p.fan_speed_m_s,
                speed_cv=p.fan_speed_noise_cv,
                speed_tau_s=p.fan_speed_noise_tau_s,
                decay_length_m=p.fan_decay_length_m,
            )
            for jet in layout.jets
        ]
        return WindField(fans, p.dt_s, rng, reach)
    if field == "N":
        inlets = [
            JetSpec(
                at=complex(*jet.at),
                axis_rad=jet.axis_rad,
                half_scope_rad=0.0,
                period_s=1.0,
                phase_rad=0.0,
                dir_sigma_rad=math.radians(p.nat_meander_deg),
                dir_tau_s=p.nat_meander_tau_s,
                speed_m_s=p.nat_speed_m_s,
                speed_cv=p.nat_gust_cv,
                speed_tau_s=p.nat_gust_tau_s,
                decay_length_m=p.nat_decay_length_m,
            )
            for jet in layout.jets
        ]
        return WindField(
            inlets,
            p.dt_s,
            rng,
            reach,
            shared_sigma_rad=math.radians(p.nat_shared_meander_deg),
            shared_tau_s=p.nat_shared_meander_tau_s,
        )
    raise ValueError(f"unknown field {field!r}; valid: M, S, N")
