"""Compiled loops of the world's two per-puff hot spots: the jets' wind lookup and the sensors'
Gaussian exponents.

A physics step asks for the wind at every puff: a few hundred points, about 45 numpy calls of
0.3-0.7 us each, so the step was bound by call overhead, not arithmetic. These loops (numba)
do the same IEEE operations, value for value and in the same order, as the numpy formulas they
replace (``WindField.velocity_reference``, ``Plume.recorded_concentration_reference``), so every
result is bit for bit the same (tests/unit/world_sim/test_physics_kernels.py checks it, and
bench/world_fingerprint.py over whole runs). Three operations stay numpy calls between the loops
because numpy's versions are not the textbook ones to the last bit: ``np.abs`` of a complex
(its modulus), ``np.exp`` (numpy's vectorised exp is not libm's) and the complex product.
Everything else is +, -, *, /, sqrt, min/max and truncation, which IEEE 754 rounds the same in
any correct implementation; the loops are compiled without fast-math, so nothing is fused or
reordered. A complex times a real is two real products, which numpy's complex-by-real product
also gives. Without numba (``COMPILED`` false) the world runs the numpy formulas themselves.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

try:
    from numba import njit

    COMPILED = True
    _compiled: Callable[[Any], Any] = njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - numba is a dependency; without it the numpy formulas
    COMPILED = False  # run instead (the same bits, slower): see WindField.velocity
    _compiled = lambda f: f  # noqa: E731

# Per jet, the columns of ``consts`` (jets, 7): 1/(U0 dt), 1/(2L U0 dt), 1/L (0: no decay),
# scale x U0, tan w, b0, entrainment.
INV, QUAD, INV_L, SCALED_U0, TAN_W, B0, ENT = range(7)


@_compiled
def jet_lookup(
    rel: np.ndarray,
    s: np.ndarray,
    table: np.ndarray,
    now: float,
    consts: np.ndarray,
    two_ln2: float,
    prof: np.ndarray,
    speed: np.ndarray,
    cross: np.ndarray,
    bear: np.ndarray,
    air: np.ndarray,
) -> None:  # pragma: no cover - compiled (checked against the numpy formulas)
    """Each jet's retarded lookup, bearing, profile exponent, speed and entrainment at ``rel``.

    rel (jets, n) complex = z - at, s (jets, n) = |rel| (numpy's modulus); table (jets, length,
    2) complex: emitted direction, air factor. Out: prof (exponent, exp to be taken), speed,
    cross (entrainment factor), bear (unit bearing), air (the air factor read), all (jets, n).
    """
    jets, n = s.shape
    for j in range(jets):
        inv, quad, inv_l = consts[j, INV], consts[j, QUAD], consts[j, INV_L]
        su0, tan_w, b0, ent = consts[j, SCALED_U0], consts[j, TAN_W], consts[j, B0], consts[j, ENT]
        for i in range(n):
            si = s[j, i]
            if si < 1e-9:  # the opening itself: any bearing
                si = 1e-9
            # Fractional history index of the emission tau(s) ago, nearest emission, ages
            # beyond the kept past read its oldest.
            pos = si * quad
            pos += inv
            pos *= si
            pos = now - pos
            pos += 0.5
            if pos < 0.0:
                pos = 0.0
            k = np.intp(pos)
            head = table[j, k, 0]
            air[j, i] = table[j, k, 1]
            inv_s = 1.0 / si
            bx = rel[j, i].real * inv_s
            by = rel[j, i].imag * inv_s
            bear[j, i] = complex(bx, by)
            w = inv_s * b0  # (tan w + b0 / s)^2
            w += tan_w
            w *= w
            p = head.real * bx
            p += head.imag * by
            p -= 1.0
            p *= two_ln2
            p /= w
            prof[j, i] = p
            if inv_l > 0.0:
                sp = si * inv_l
                sp += 1.0
                sp = su0 / sp
            else:
                sp = su0
            speed[j, i] = sp
            c = head.imag * bx
            c -= head.real * by
            w += c * c
            w = math.sqrt(w)
            c /= w
            c *= sp
            c *= ent
            cross[j, i] = c


@_compiled
def jet_sum(
    prof: np.ndarray,
    speed: np.ndarray,
    air: np.ndarray,
    bear: np.ndarray,
    cross: np.ndarray,
    consts: np.ndarray,
    room_x: float,
    room_y: float,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled (checked against the numpy formulas)
    """out = sum over jets (in order) of air (profile speed) + entrainment, then + the room flow.

    prof holds exp(exponent), air the air factor times the bearing (numpy's complex product).
    """
    jets, n = prof.shape
    for i in range(n):
        ox = 0.0
        oy = 0.0
        for j in range(jets):
            p = prof[j, i] * speed[j, i]
            a = air[j, i]
            ax = a.real * p
            ay = a.imag * p
            if consts[j, ENT] > 0.0:
                # i bearing x cross: (-b_y c, b_x c)
                c = cross[j, i]
                b = bear[j, i]
                ax += (-b.imag) * c
                ay += b.real * c
            if j == 0:
                ox = ax
                oy = ay
            else:
                ox += ax
                oy += ay
        ox += room_x
        oy += room_y
        out[i] = complex(ox, oy)


@_compiled
def puff_radii_sq(
    c: np.ndarray, growth: float, t: np.ndarray, counts: np.ndarray, r2: np.ndarray
) -> None:  # pragma: no cover - compiled (checked against the numpy formulas)
    """The puffs' squared radii at every recorded step: r2 (steps, width) = c + gamma t, where
    c (width) = r^2 - gamma t_birth, t (steps); the puffs not yet born at a step (index
    ``counts[s]`` and up) get r^2 = inf there. Nothing here reads the robots."""
    steps, width = r2.shape
    for s in range(steps):
        g = growth * t[s]
        for i in range(width):
            r2[s, i] = c[i] + g if i < counts[s] else np.inf


@_compiled
def sensor_exponents(
    zq: np.ndarray, z: np.ndarray, r2: np.ndarray, expo: np.ndarray
) -> None:  # pragma: no cover - compiled (checked against the numpy formulas)
    """The Gaussian exponents -|zq - z|^2 / (2 r^2) of every recorded step, sensor and puff.

    zq (steps, m) complex, z (steps, width) complex, r2 (steps, width) from ``puff_radii_sq``.
    Out: expo (steps, m, width).
    """
    steps, m = zq.shape
    width = z.shape[1]
    for s in range(steps):
        for q in range(m):
            qx = zq[s, q].real
            qy = zq[s, q].imag
            for i in range(width):
                dx = qx - z[s, i].real
                dy = qy - z[s, i].imag
                dx *= dx
                dy *= dy
                dx += dy
                expo[s, q, i] = dx * (-0.5 / r2[s, i])
