"""Wind fields M, S and N (design §4) as jets of air parcels that travel straight from the inlet.

Every field is made of jets: the oscillating fan head (M, S) or the door and window of the
naturally ventilated lab (N). design §4: each air parcel leaves the inlet in the direction the head
points at that moment (plus OU noise) and travels straight on, its speed decaying with distance,
U(s) = U0 / (1 + s/L), so it reaches distance s after tau(s) = (s + s^2 / 2L) / U0. At distance
s the jet's air therefore fills a cone of finite angular width centred on phi(t - tau(s)), the
direction emitted at the retarded time. Inside it the wind is the velocity of the parcel there:
radial (directed away from the inlet, so upwind points back to it), of speed

    U(s) * f(t - tau) * exp(-ln 2 * (delta / w)^2),   delta = bearing - phi(t - tau(s)),

with f the emitted speed factor (1 + OU gust, floored at 0.1) and w(s) the jet's angular
half-width at half maximum: a free jet of half-width b0 at the opening (the fan head's radius,
half the door's width) spreading at tan w, so tan w(s) = tan w + b0 / s (wide near the opening,
about 12 deg far from a fan). The Gaussian is taken on the chord, 2 (1 - cos delta) / tan^2 w(s)
for (delta / w(s))^2, the same within a few % inside the jet and with no arctan. The
air also carries a small coloured direction noise (OU, turns the radial wind by a few degrees).
Outside a jet the room's air is entrained towards it: a crosswind drift towards the centre
line of up to ``entrainment`` U(s) (free jets entrain ambient air; without it puffs that
diffuse out of a sweeping jet would pile up in still air). Everywhere there is the weak room flow: a spatially uniform OU vector (rms
``room_flow_m_s``), added everywhere. Several jets (N) add up.

Emission direction phi = axis + (scope/2) sin(2 pi t / T + phase) + OU noise (+ a shared OU
meander for N). The OU processes are exact discretisations (AR(1)), generated ahead in blocks by
the recursion ``_ou`` runs; lookups only ever read the past. Positions and velocities are complex
numbers x + iy (m, m/s): one numpy op moves both axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.world_sim.layout import Jet, Layout
from services.world_sim.params import WorldParams
from services.world_sim.physics_kernels import COMPILED, SCALED_U0, jet_lookup, jet_sum

_BLOCK = 512  # emission steps generated ahead at a time
_LN2 = math.log(2.0)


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
    half_width_rad: float = math.radians(12.0)  # far-field spreading, half-width at half max
    opening_half_width_m: float = 0.0  # the jet's half-width at the opening (fan head radius)
    entrainment: float = 0.0  # inflow towards the jet outside it, fraction of U(s)
    air_dir_sigma_rad: float = 0.0  # OU direction noise carried with the air, stationary std

    def travel_time_s(self, s_m: np.ndarray) -> np.ndarray:
        """Travel time of a parcel from the opening to distance ``s_m`` (integral of ds / U)."""
        if self.decay_length_m <= 0.0:
            straight: np.ndarray = s_m / self.speed_m_s
            return straight
        out: np.ndarray = (s_m + s_m * s_m / (2.0 * self.decay_length_m)) / self.speed_m_s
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
    # x_k = a x_(k-1) + b e_k, each product and sum rounded in the order of scipy's lfilter (its
    # transposed direct form: y = z + b e, then z = a y), which generated these streams before:
    # the same bits. A plain loop, so that a simulator's start does not import scipy.signal
    # (0.7-0.9 s of its start, docs/performance.md section 8.3); 512 steps take about 0.1 ms.
    out = np.empty(n)
    z = a * x0
    for k, e in enumerate(rng.standard_normal(n).tolist()):
        y = z + b * e
        out[k] = y
        z = a * y
    return out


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
        room_flow_m_s: float = 0.0,
        room_flow_tau_s: float = 10.0,
    ) -> None:
        self.jets = jets
        self.dt_s = dt_s
        self._rng = rng
        self._shared = (shared_sigma_rad, shared_tau_s)
        # Room flow: each component an OU of std rms / sqrt(2), so |room flow| has rms ``rms``.
        self._room = (room_flow_m_s / math.sqrt(2.0), room_flow_tau_s)
        # Oldest air still in the room: the slowest parcel across the room's diagonal.
        self.max_age_s = max(float(j.travel_time_s(np.array([reach_m]))[0]) for j in jets)
        self._keep = math.ceil(self.max_age_s / dt_s) + 2
        # _table[j, i] = (exp(i phi), f exp(i eta)) of jet j's emission i: the unit emitted
        # direction, and the speed factor times the carried direction noise.
        self._table = np.zeros((len(jets), self._keep + 4 * _BLOCK, 2), dtype=np.complex128)
        self._room_hist = np.zeros(self._table.shape[1], dtype=np.complex128)
        self._room_state = 0j
        self._filled = 0  # emissions generated so far in _table (indices < _filled)
        self._offset = 0  # global step number of _table[:, 0]
        self._ou_state = np.zeros((len(jets), 3))  # direction, speed, air direction OU states
        self._shared_state = 0.0
        # Per jet: position, 1/(U0 dt), 1/(2L U0 dt), 1/L (0: no decay), U0, 2 ln2, tan w, b0,
        # entrainment coefficient.
        self._consts = [
            (
                j.at,
                1.0 / (j.speed_m_s * dt_s),
                (0.5 / j.decay_length_m if j.decay_length_m > 0 else 0.0) / (j.speed_m_s * dt_s),
                1.0 / j.decay_length_m if j.decay_length_m > 0 else 0.0,
                j.speed_m_s,
                2.0 * _LN2,
                math.tan(j.half_width_rad),
                j.opening_half_width_m,
                j.entrainment,
            )
            for j in jets
        ]
        # The same constants as columns for the compiled lookup (physics_kernels.jet_lookup);
        # its SCALED_U0 column is U0 times the scale of the current call.
        self._kernel_consts = np.array(
            [
                (inv, quad, inv_l, u0, tan_w, b0, ent)
                for _, inv, quad, inv_l, u0, _, tan_w, b0, ent in self._consts
            ]
        )
        self._u0 = [j.speed_m_s for j in jets]
        self._kernel_scale = 1.0
        self._at_col = np.array([j.at for j in jets], dtype=np.complex128)[:, None]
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
        if self._filled + count > self._table.shape[1]:
            # Keep only what a lookup can still reach; shift it to the front.
            drop = max(0, (self.n - self._offset) - self._keep)
            self._table[:, : self._filled - drop] = self._table[:, drop : self._filled]
            self._room_hist[: self._filled - drop] = self._room_hist[drop : self._filled]
            self._filled -= drop
            self._offset += drop
        steps = self._offset + self._filled + np.arange(count)
        t = steps * self.dt_s
        sig, tau = self._shared
        shared = _ou(self._rng, count, sig, tau, self.dt_s, self._shared_state)
        if count and sig > 0.0:
            self._shared_state = float(shared[-1])
        rsig, rtau = self._room
        st = self._room_state
        room = _ou(self._rng, count, rsig, rtau, self.dt_s, st.real) + 1j * _ou(
            self._rng, count, rsig, rtau, self.dt_s, st.imag
        )
        if count:
            self._room_state = complex(room[-1])
        self._room_hist[self._filled : self._filled + count] = room
        for j, jet in enumerate(self.jets):
            d = _ou(
                self._rng, count, jet.dir_sigma_rad, jet.dir_tau_s, self.dt_s, self._ou_state[j, 0]
            )
            g = _ou(
                self._rng, count, jet.speed_cv, jet.speed_tau_s, self.dt_s, self._ou_state[j, 1]
            )
            eta = _ou(
                self._rng,
                count,
                jet.air_dir_sigma_rad,
                jet.speed_tau_s,
                self.dt_s,
                self._ou_state[j, 2],
            )
            if count:
                self._ou_state[j] = (d[-1], g[-1], eta[-1])
            angle = jet.axis_rad + jet.half_scope_rad * np.sin(
                2.0 * np.pi * t / jet.period_s + jet.phase_rad
            )
            # Gusts cannot reverse the flow: the speed factor stays above 0.1.
            factor = np.maximum(1.0 + g, 0.1)
            new = slice(self._filled, self._filled + count)
            self._table[j, new, 0] = np.exp(1j * (angle + d + shared))
            self._table[j, new, 1] = factor * np.exp(1j * eta)
        self._filled += count

    def advance(self) -> None:
        self.n += 1
        # Keep one emission beyond "now" so an interpolation at age 0 has its right neighbour.
        if self.n - self._offset + 1 >= self._filled:
            self._generate(_BLOCK)

    def _jet_velocity_reference(self, j: int, z: np.ndarray, scale: float) -> np.ndarray:
        """scale x wind of jet j at z: the parcel there, radial, in the retarded jet's profile."""
        at, inv, quad, inv_l, u0, two_ln2, tan_w, b0, ent = self._consts[j]
        rel = z - at
        s = np.abs(rel)
        np.maximum(s, 1e-9, out=s)  # the opening itself: any bearing
        # Fractional history index of the emission tau(s) ago: tau / dt = s (1 + s/2L) / (U0 dt)
        # (in-place operations: this runs for every puff at every step).
        pos = s * quad
        pos += inv
        pos *= s
        np.subtract(float(self.n - self._offset), pos, out=pos)
        pos += 0.5  # nearest emission: 1 step of 0.05 s turns the head by well under 1 deg
        np.maximum(pos, 0.0, out=pos)  # ages beyond the kept past read its oldest
        i0 = pos.astype(np.intp)
        head: np.ndarray = self._table[j, :, 0][i0]
        air: np.ndarray = self._table[j, :, 1][i0]
        inv_s = np.reciprocal(s)
        rel *= inv_s  # unit bearing from the opening
        # Angular half-width at s: tan w(s) = tan w + b0 / s (a jet of half-width b0 at the
        # opening spreading at tan w). cos(delta) = Re(head * conj(bearing)); the profile is
        # exp(-2 ln2 (1 - cos delta) / tan^2 w(s)) = exp(-ln2 (delta / w(s))^2) in the jet.
        inv_s *= b0
        inv_s += tan_w
        inv_s *= inv_s
        prof = head.real * rel.real
        prof += head.imag * rel.imag
        prof -= 1.0
        prof *= two_ln2
        prof /= inv_s
        np.exp(prof, out=prof)
        if inv_l > 0.0:
            speed = s * inv_l
            speed += 1.0
            np.divide(scale * u0, speed, out=speed)
        else:
            speed = np.full(s.shape, scale * u0)
        prof *= speed
        air *= rel
        air *= prof
        if ent > 0.0:
            # Entrainment: outside the jet the room's air drifts crosswind towards its centre
            # line (sin delta = Im(head conj(bearing)) says which side), at up to ent U(s).
            cross = head.imag * rel.real
            cross -= head.real * rel.imag
            inv_s += cross * cross
            np.sqrt(inv_s, out=inv_s)
            cross /= inv_s
            cross *= speed
            cross *= ent
            air += (1j * rel) * cross
        return air

    def velocity(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """Wind (u + iv, m/s) at positions ``z`` (complex, m) now, times ``scale``.

        ``scale = dt`` gives the displacement of one step at the cost of no extra operation.
        The arithmetic is ``velocity_reference``'s, bit for bit, in a few compiled loops
        (physics_kernels.py) instead of about 45 numpy calls per jet.
        """
        z = np.asarray(z)
        if not COMPILED:  # pragma: no cover - numba is a dependency
            return self.velocity_reference(z, scale)
        if z.ndim != 1:
            return self.velocity(z.ravel(), scale).reshape(z.shape)
        n, jets = len(z), len(self.jets)
        now = self.n - self._offset
        room = scale * self._room_hist[now]
        if scale != self._kernel_scale:  # the speed's numerator scale U0, as the formulas
            self._kernel_consts[:, SCALED_U0] = [scale * u0 for u0 in self._u0]
            self._kernel_scale = scale
        prof, speed, cross = np.empty((3, jets, n))
        bear, air = np.empty((2, jets, n), dtype=np.complex128)
        rel = z - self._at_col  # (jets, n)
        # numpy's modulus, exp and complex product are called exactly as the formulas call
        # them, one jet's 1-D row at a time: numpy takes another code path for some shapes
        # (an in-place complex product of one element is not its vectorised one to the bit).
        if jets == 1:
            s = np.abs(rel[0]).reshape(1, n)
        else:
            s = np.empty((jets, n))
            for j in range(jets):
                s[j] = np.abs(rel[j])
        jet_lookup(
            rel, s, self._table, float(now), self._kernel_consts, 2.0 * _LN2,
            prof, speed, cross, bear, air,
        )  # fmt: skip
        for j in range(jets):
            row = prof[j]
            np.exp(row, out=row)  # exp(-ln2 (delta / w(s))^2) in the jet
            row = air[j]
            row *= bear[j]
        out = np.empty(n, dtype=np.complex128)
        jet_sum(prof, speed, air, bear, cross, self._kernel_consts, room.real, room.imag, out)
        return out

    def velocity_reference(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """``velocity`` in plain numpy, one jet at a time: the formulas (module docstring) as
        array operations, which the compiled loops reproduce bit for bit (the tests compare)."""
        out = self._jet_velocity_reference(0, z, scale)
        for j in range(1, len(self.jets)):
            out += self._jet_velocity_reference(j, z, scale)
        out += scale * self._room_hist[self.n - self._offset]
        return out

    def jet_profile(self, z: np.ndarray) -> np.ndarray:
        """The strongest jet's angular profile (0..1) at ``z`` now: 1 on a jet's centre line."""
        best = np.zeros(z.shape)
        for j, (at, inv, quad, _, _, two_ln2, tan_w, b0, _) in enumerate(self._consts):
            rel = z - at
            s = np.maximum(np.abs(rel), 1e-9)
            age = s * (inv + quad * s)
            idx = np.maximum(np.round(self.n - self._offset - age), 0).astype(np.intp)
            head = self._table[j, :, 0][idx]
            cos_d = (head * np.conj(rel / s)).real / np.abs(head)
            width2 = (tan_w + b0 / s) ** 2
            best = np.maximum(best, np.exp(-two_ln2 * (1.0 - cos_d) / width2))
        return best


@dataclass(frozen=True)
class _Source:
    """What differs between a fan of fields M and S and an inlet of field N (``WorldParams``)."""

    half_scope_rad: float
    period_s: float
    dir_sigma_deg: float
    dir_tau_s: float
    speed_m_s: float
    speed_cv: float
    speed_tau_s: float
    decay_length_m: float
    half_width_deg: float
    opening_half_width_m: float

    def jet(self, jet: Jet, phase_rad: float, p: WorldParams) -> JetSpec:
        return JetSpec(
            at=complex(*jet.at),
            axis_rad=jet.axis_rad,
            half_scope_rad=self.half_scope_rad,
            period_s=self.period_s,
            phase_rad=phase_rad,
            dir_sigma_rad=math.radians(self.dir_sigma_deg),
            dir_tau_s=self.dir_tau_s,
            speed_m_s=self.speed_m_s,
            speed_cv=self.speed_cv,
            speed_tau_s=self.speed_tau_s,
            decay_length_m=self.decay_length_m,
            half_width_rad=math.radians(self.half_width_deg),
            opening_half_width_m=self.opening_half_width_m,
            entrainment=p.jet_entrainment,
            air_dir_sigma_rad=math.radians(p.air_dir_noise_deg),
        )


def build_wind(field: str, layout: Layout, p: WorldParams, rng: np.random.Generator) -> WindField:
    """The wind of field M, S or N in its layout, seeded from ``rng``."""
    reach = math.hypot(layout.x_m, layout.y_m)
    if field in ("M", "S"):
        scope = p.fan_scope_m_deg if field == "M" else p.fan_scope_s_deg
        fan = _Source(
            half_scope_rad=math.radians(scope) / 2.0,
            period_s=p.fan_period_s,
            dir_sigma_deg=p.fan_dir_noise_deg,
            dir_tau_s=p.fan_dir_noise_tau_s,
            speed_m_s=p.fan_speed_m_s,
            speed_cv=p.fan_speed_noise_cv,
            speed_tau_s=p.fan_speed_noise_tau_s,
            decay_length_m=p.fan_decay_length_m,
            half_width_deg=p.fan_jet_half_width_deg,
            opening_half_width_m=p.fan_head_radius_m,
        )
        # one phase draw per fan, in layout order
        fans = [fan.jet(jet, float(rng.uniform(0.0, 2.0 * math.pi)), p) for jet in layout.jets]
        return WindField(
            fans,
            p.dt_s,
            rng,
            reach,
            room_flow_m_s=p.room_flow_m_s,
            room_flow_tau_s=p.room_flow_tau_s,
        )
    if field == "N":
        inlet = _Source(
            half_scope_rad=0.0,  # an opening does not sweep
            period_s=1.0,
            dir_sigma_deg=p.nat_meander_deg,
            dir_tau_s=p.nat_meander_tau_s,
            speed_m_s=p.nat_speed_m_s,
            speed_cv=p.nat_gust_cv,
            speed_tau_s=p.nat_gust_tau_s,
            decay_length_m=p.nat_decay_length_m,
            half_width_deg=p.nat_jet_half_width_deg,
            opening_half_width_m=p.nat_opening_half_width_m,
        )
        return WindField(
            [inlet.jet(jet, 0.0, p) for jet in layout.jets],
            p.dt_s,
            rng,
            reach,
            shared_sigma_rad=math.radians(p.nat_shared_meander_deg),
            shared_tau_s=p.nat_shared_meander_tau_s,
            room_flow_m_s=p.room_flow_m_s,
            room_flow_tau_s=p.room_flow_tau_s,
        )
    raise ValueError(f"unknown field {field!r}; valid: M, S, N")
