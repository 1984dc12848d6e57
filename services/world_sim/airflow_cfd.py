"""A computed airflow for the lab (world setting ``airflow = "cfd"``, docs/world_sim.md).

A time-resolved two-dimensional incompressible flow of the 7 m x 5 m room, solved once per field
and setting and then sampled by interpolation (``CfdWind``), in place of the kinematic jets of
``wind.py``. Pure: the solve is a function of its settings; the cache is ``airflow_cache.py``.

The solver is a projection method (Chorin) on a staggered (MAC) grid of square cells of side dx:

- advection: semi-Lagrangian, a midpoint (RK2) back-trace and bilinear interpolation
  (``scipy.ndimage.map_coordinates``, order 1), unconditionally stable;
- closure: a Prandtl mixing-length eddy viscosity nu_t = l_m^2 |S|, |S| = sqrt(2 S_ij S_ij),
  plus the air's molecular 1.5e-5 m^2/s, applied as nu grad^2 u, explicitly, sub-cycled within
  its stability bound. l_m (``cfd_mixing_length_m``, 0.3 m) is a property of the flow, not of
  the grid, and was calibrated so that the free jet spreads at the plane jet's classical rate
  (half-width b = 0.10 x; ``bench/airflow_validation.py``). A two-dimensional flow has no
  vortex stretching, so without this closure a jet hardly spreads at all: the 3-D turbulence
  that mixes a real jet is what nu_t stands for;
- pressure: grad^2 p = div u* / dt with dp/dn = 0 on every boundary (all normal velocities are
  prescribed), one cell's p pinned; the sparse matrix is LU-factorised once (``scipy.sparse
  .linalg.splu``) and every step is one back-substitution, then u = u* - dt grad p, so the
  discrete divergence is zero to round-off (``bench/airflow_validation.py`` measures it).

Boundaries: walls with no slip (normal velocity 0, tangential mirrored through ghost cells);
inlets (fan head of fields M, S; door and window of N) prescribe the inflow vector U (cos phi,
sin phi) on their wall faces and in a forced patch of cells one head radius deep in front of them
(standing in for the fan's louvres / the opening's throat, so the emitted direction is the head's
and not only the wall-normal one), at a speed scaled so that the opening's whole cells carry its
true momentum flux; one outlet per field (``OUTLETS``) lets out, as a uniform
plug, exactly the volume the inlets let in at that step, so the discrete problem is compatible.

Fans: phi = axis + (scope / 2) sin(2 pi t / T), T = ``fan_period_s``, constant speed U0; the
solve starts at t = 0 and records, after a spin-up rounded up to whole fan periods, a whole
number of fan periods. Openings (field N): their meanders (own and shared) and gusts with the
OU processes' spectra and variances of ``wind.py``, but periodic over the record (so the record
repeats without a jump), drawn from a generator of fixed seed (``_INLET_SEED``): the cached flow
is one deterministic sample of that weather. Everything is float64 numpy and scipy on one thread, so a
rerun gives the same bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates
from scipy.sparse import csc_matrix, diags, identity, kron
from scipy.sparse.linalg import splu

from services.world_sim.layout import Layout
from services.world_sim.params import WorldParams

SOLVER_VERSION = "cfd-mac-4"  # part of the cache key: bump on any change to what is computed
_NU_AIR = 1.5e-5  # m^2/s
_FRAME_S = 0.2  # target spacing of the recorded frames (s); a divisor of T is used
_CFL_DT = 0.05  # s at 0.1 m cells: the world's physics step; scaled with dx
_INLET_SEED = 20260  # the fixed weather of field N's openings in the cached flow

# Where the air leaves (our choice; the paper's lab gives none): an opening centred in the wall
# facing the inlets, 1 m wide for the fan (0.5 m/s out) and 2 m for N, whose two 1 m inlets let
# in about 1.6 m^2/s (0.8 m/s out, beside the start zone). (wall, centre along it m, width m); wall: "x1" is x = 7, "y1" y = 5.
OUTLETS: dict[str, tuple[str, float, float]] = {
    "M": ("x1", 2.5, 1.0),
    "S": ("x1", 2.5, 1.0),
    "N": ("y1", 3.5, 2.0),
}


@dataclass(frozen=True)
class Inlet:
    """One inflow on a wall: x = 0 ("x0") or y = 0 ("y0"), centred at ``centre`` along it."""

    wall: str
    centre_m: float
    half_width_m: float
    axis_rad: float
    half_scope_rad: float  # fan sweep amplitude (0 for an opening)
    speed_m_s: float
    meander_sigma_rad: float = 0.0
    meander_tau_s: float = 1.0
    gust_cv: float = 0.0
    gust_tau_s: float = 1.0


@dataclass(frozen=True)
class FlowSpec:
    """Everything a solve depends on (its ``repr`` is hashed into the cache key)."""

    field: str
    x_m: float
    y_m: float
    cell_m: float
    period_s: float
    spin_up_s: float
    record_s: float
    inlets: tuple[Inlet, ...]
    outlet: tuple[str, float, float]
    shared_sigma_rad: float = 0.0
    shared_tau_s: float = 1.0
    mixing_length_m: float = 0.3
    version: str = SOLVER_VERSION

    @property
    def shape(self) -> tuple[int, int]:
        return round(self.x_m / self.cell_m), round(self.y_m / self.cell_m)

    @property
    def frames_per_period(self) -> int:
        return max(4, round(self.period_s / _FRAME_S))

    @property
    def frame_s(self) -> float:
        return self.period_s / self.frames_per_period

    @property
    def steps_per_frame(self) -> int:
        dt_max = _CFL_DT * self.cell_m / 0.1
        return max(1, math.ceil(self.frame_s / min(dt_max, _CFL_DT) - 1e-9))

    @property
    def dt_s(self) -> float:
        return self.frame_s / self.steps_per_frame

    @property
    def spin_up_frames(self) -> int:
        return self.frames_per_period * math.ceil(self.spin_up_s / self.period_s - 1e-9)

    @property
    def record_frames(self) -> int:
        return self.frames_per_period * max(1, math.ceil(self.record_s / self.period_s - 1e-9))


def flow_spec(field: str, layout: Layout, p: WorldParams) -> FlowSpec:
    """The solve that ``airflow = "cfd"`` asks for in field M, S or N."""
    if field in ("M", "S"):
        scope = p.fan_scope_m_deg if field == "M" else p.fan_scope_s_deg
        inlets = tuple(
            Inlet(
                wall=_wall_of(jet.at, layout),
                centre_m=jet.at[1] if _wall_of(jet.at, layout) == "x0" else jet.at[0],
                half_width_m=p.fan_head_radius_m,
                axis_rad=jet.axis_rad,
                half_scope_rad=math.radians(scope) / 2.0,
                speed_m_s=p.fan_speed_m_s,
            )
            for jet in layout.jets
        )
        shared = (0.0, 1.0)
    elif field == "N":
        inlets = tuple(
            Inlet(
                wall=_wall_of(jet.at, layout),
                centre_m=jet.at[1] if _wall_of(jet.at, layout) == "x0" else jet.at[0],
                half_width_m=p.nat_opening_half_width_m,
                axis_rad=jet.axis_rad,
                half_scope_rad=0.0,
                speed_m_s=p.nat_speed_m_s,
                meander_sigma_rad=math.radians(p.nat_meander_deg),
                meander_tau_s=p.nat_meander_tau_s,
                gust_cv=p.nat_gust_cv,
                gust_tau_s=p.nat_gust_tau_s,
            )
            for jet in layout.jets
        )
        shared = (math.radians(p.nat_shared_meander_deg), p.nat_shared_meander_tau_s)
    else:
        raise ValueError(f"unknown field {field!r}; valid: M, S, N")
    return FlowSpec(
        field=field,
        x_m=layout.x_m,
        y_m=layout.y_m,
        cell_m=p.cfd_cell_m,
        period_s=p.fan_period_s,
        spin_up_s=p.cfd_spin_up_s,
        record_s=p.cfd_record_s,
        inlets=inlets,
        outlet=OUTLETS[field],
        shared_sigma_rad=shared[0],
        shared_tau_s=shared[1],
        mixing_length_m=p.cfd_mixing_length_m,
    )


def _wall_of(at: tuple[float, float], layout: Layout) -> str:
    if at[0] <= 1e-9:
        return "x0"
    if at[1] <= 1e-9:
        return "y0"
    raise ValueError(f"inlet at {at} is not on the x = 0 or y = 0 wall")


def _span(centre: float, half: float, n: int, dx: float) -> np.ndarray:
    """Cells 0..n-1 along a wall whose centre lies inside the opening (at least one)."""
    c = (np.arange(n) + 0.5) * dx
    inside = np.abs(c - centre) < half + 1e-9
    if not inside.any():
        inside[min(n - 1, max(0, int(centre / dx)))] = True
    return np.flatnonzero(inside)


class Solver:
    """The projection solver of one ``FlowSpec``; ``run()`` gives the recorded frames."""

    def __init__(self, spec: FlowSpec) -> None:
        self.spec = spec
        nx, ny = spec.shape
        self.nx, self.ny, self.dx, self.dt = nx, ny, spec.cell_m, spec.dt_s
        self.u = np.zeros((nx + 1, ny))  # x-faces: u[i, j] at (i dx, (j + 1/2) dx)
        self.v = np.zeros((nx, ny + 1))  # y-faces: v[i, j] at ((i + 1/2) dx, j dx)
        self._lu = splu(self._laplacian())
        self._rng = np.random.default_rng(_INLET_SEED)
        steps = (spec.spin_up_frames + spec.record_frames) * spec.steps_per_frame + 1
        self._dirs, self._speeds = self._inflow_history(steps)
        self.step_n = 0
        dx = self.dx
        iu, ju = np.meshgrid(np.arange(nx + 1), np.arange(ny), indexing="ij")
        iv, jv = np.meshgrid(np.arange(nx), np.arange(ny + 1), indexing="ij")
        self._faces = ((iu * dx, (ju + 0.5) * dx), ((iv + 0.5) * dx, jv * dx))
        # Face spans of the inlets on their walls and of their forced patches (one head radius
        # deep, at least one cell).
        self._inlet_cells: list[tuple[np.ndarray, int, float]] = []
        for inl in spec.inlets:
            n_along = ny if inl.wall == "x0" else nx
            span = _span(inl.centre_m, inl.half_width_m, n_along, dx)
            depth = max(1, round(max(inl.half_width_m, dx) / dx))
            # The opening on the grid is a whole number of cells: its speed is scaled so that
            # it carries the true momentum flux U0^2 (2 b0), which sets a jet's far field.
            gain = math.sqrt(2.0 * inl.half_width_m / (len(span) * dx)) if inl.half_width_m else 1.0
            self._inlet_cells.append((span, depth, gain))
        wall, centre, width = spec.outlet
        self._outlet = _span(centre, width / 2.0, ny if wall == "x1" else nx, dx)

    def _laplacian(self) -> csc_matrix:
        """Cell-centred grad^2 with dp/dn = 0 on all walls, times dx^2, cell 0 pinned."""

        def lap1(n: int) -> csc_matrix:
            main = -2.0 * np.ones(n)
            main[0] = main[-1] = -1.0
            return csc_matrix(diags([np.ones(n - 1), main, np.ones(n - 1)], [-1, 0, 1]))

        a = kron(lap1(self.nx), identity(self.ny)) + kron(identity(self.nx), lap1(self.ny))
        a = a.tolil()
        a[0, :] = 0.0
        a[0, 0] = 1.0
        return csc_matrix(a)

    def _inflow_history(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Per inlet, emitted direction (rad) and speed (m/s) at every step.

        The openings' meanders and gusts repeat with the record's length, so the recorded flow,
        once the spin-up has forgotten the start, is periodic as the fans' is and its repeat in
        a run has no jump (``_periodic_ou``)."""
        spec, dt = self.spec, self.dt
        t = np.arange(steps) * dt
        cycle = spec.record_frames * spec.steps_per_frame
        shared = self._periodic_ou(steps, cycle, spec.shared_sigma_rad, spec.shared_tau_s)
        dirs, speeds = [], []
        for inl in spec.inlets:
            meander = self._periodic_ou(steps, cycle, inl.meander_sigma_rad, inl.meander_tau_s)
            gust = self._periodic_ou(steps, cycle, inl.gust_cv, inl.gust_tau_s)
            sweep = inl.half_scope_rad * np.sin(2.0 * np.pi * t / spec.period_s)
            dirs.append(inl.axis_rad + sweep + meander + shared)
            speeds.append(inl.speed_m_s * np.maximum(1.0 + gust, 0.1))
        return np.array(dirs), np.array(speeds)

    def _periodic_ou(self, steps: int, cycle: int, sigma: float, tau_s: float) -> np.ndarray:
        """``steps`` values of a stationary Gaussian process of std ``sigma`` with the OU
        spectrum (time scale ``tau_s``) that repeats every ``cycle`` steps: random Fourier
        coefficients on the cycle's harmonics, weighted by the Lorentzian 1 / (1 + (w tau)^2)
        and scaled to the variance."""
        if sigma == 0.0:
            return np.zeros(steps)
        freq = np.fft.rfftfreq(cycle, self.dt)
        weight = 1.0 / (1.0 + (2.0 * np.pi * freq * tau_s) ** 2)
        weight[0] = 0.0  # zero mean
        coef = np.sqrt(weight) * (
            self._rng.standard_normal(len(freq)) + 1j * self._rng.standard_normal(len(freq))
        )
        one = np.fft.irfft(coef, n=cycle)
        one *= sigma / float(np.std(one))
        out: np.ndarray = one[np.arange(steps) % cycle]
        return out

    # -- boundary values -------------------------------------------------------------------
    def _apply_inflow(
        self, u: np.ndarray, v: np.ndarray
    ) -> tuple[list[tuple[str, np.ndarray, float]], float]:
        """Set the inlets' faces and forced patches; return tangential wall values and the
        volume flux in (m^2/s)."""
        n = self.step_n
        tangential = []
        q_in = 0.0
        for k, inl in enumerate(self.spec.inlets):
            span, depth, gain = self._inlet_cells[k]
            phi, s = self._dirs[k, n], gain * self._speeds[k, n]
            ux, uy = s * math.cos(phi), s * math.sin(phi)
            if inl.wall == "x0":
                u[0 : depth + 1, span] = ux
                v[0:depth, span] = uy
                v[0:depth, span + 1] = uy
                q_in += ux * self.dx * len(span)
                tangential.append(("x0", span, uy))
            else:
                v[span, 0 : depth + 1] = uy
                u[span, 0:depth] = ux
                u[span + 1, 0:depth] = ux
                q_in += uy * self.dx * len(span)
                tangential.append(("y0", span, ux))
        return tangential, q_in

    def _apply_outflow(self, u: np.ndarray, v: np.ndarray, q_in: float) -> None:
        wall = self.spec.outlet[0]
        out = q_in / (self.dx * len(self._outlet))
        if wall == "x1":
            u[self.nx, self._outlet] = out
        else:
            v[self._outlet, self.ny] = out

    def _padded(
        self, u: np.ndarray, v: np.ndarray, tangential: list[tuple[str, np.ndarray, float]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """u with ghost rows below/above (y), v with ghost columns left/right (x): no slip,
        u_ghost = 2 u_wall - u_inside, u_wall the inlets' tangential velocity (else 0)."""
        up = np.empty((u.shape[0], u.shape[1] + 2))
        up[:, 1:-1] = u
        up[:, 0] = -u[:, 0]
        up[:, -1] = -u[:, -1]
        vp = np.empty((v.shape[0] + 2, v.shape[1]))
        vp[1:-1] = v
        vp[0] = -v[0]
        vp[-1] = -v[-1]
        for wall, span, value in tangential:
            if wall == "x0":  # v faces at y = j dx for j in span and span + 1 touch the inlet
                faces = np.union1d(span, span + 1)
                vp[0, faces] = 2.0 * value - v[0, faces]
            else:
                faces = np.union1d(span, span + 1)
                up[faces, 0] = 2.0 * value - u[faces, 0]
        return up, vp

    # -- one step --------------------------------------------------------------------------
    def step(self) -> None:
        dx, dt, nx, ny = self.dx, self.dt, self.nx, self.ny
        u, v = self.u, self.v
        tangential, q_in = self._apply_inflow(u, v)
        self._apply_outflow(u, v, q_in)
        up, vp = self._padded(u, v, tangential)

        def sample(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # u grid: (i, j + 1) index of (i dx, (j + 1/2) dx) in up; v: (i + 1, j) in vp.
            su = map_coordinates(up, [x / dx, y / dx + 0.5], order=1, mode="nearest")
            sv = map_coordinates(vp, [x / dx + 0.5, y / dx], order=1, mode="nearest")
            return su, sv

        def advect(
            x: np.ndarray,
            y: np.ndarray,
            off: tuple[float, float],
            padded: np.ndarray,
        ) -> np.ndarray:
            a, b = sample(x, y)
            xm, ym = x - 0.5 * dt * a, y - 0.5 * dt * b
            a, b = sample(xm, ym)
            xb = np.clip(x - dt * a, 0.0, nx * dx)
            yb = np.clip(y - dt * b, 0.0, ny * dx)
            out: np.ndarray = map_coordinates(
                padded, [xb / dx + off[0], yb / dx + off[1]], order=1, mode="nearest"
            )
            return out

        (xu, yu), (xv, yv) = self._faces
        u_new = advect(xu, yu, (0.0, 0.5), up)
        v_new = advect(xv, yv, (0.5, 0.0), vp)

        # Eddy viscosity nu_t = l_m^2 |S| at cell centres (from the field at the step's start),
        # on faces by averaging.
        dudx = (u[1:] - u[:-1]) / dx
        dvdy = (v[:, 1:] - v[:, :-1]) / dx
        dudy = (up[:, 1:] - up[:, :-1]) / dx  # at corners (nx + 1, ny + 1)
        dvdx = (vp[1:] - vp[:-1]) / dx  # at corners (nx + 1, ny + 1)
        shear = dudy + dvdx
        shear_c = 0.25 * (shear[:-1, :-1] + shear[1:, :-1] + shear[:-1, 1:] + shear[1:, 1:])
        strain = np.sqrt(2.0 * dudx**2 + 2.0 * dvdy**2 + shear_c**2)
        nu = _NU_AIR + self.spec.mixing_length_m**2 * strain
        nu_u = np.empty((nx + 1, ny))
        nu_u[1:-1] = 0.5 * (nu[1:] + nu[:-1])
        nu_u[0], nu_u[-1] = nu[0], nu[-1]
        nu_v = np.empty((nx, ny + 1))
        nu_v[:, 1:-1] = 0.5 * (nu[:, 1:] + nu[:, :-1])
        nu_v[:, 0], nu_v[:, -1] = nu[:, 0], nu[:, -1]

        # Prescribed normal velocities on every boundary face, inlets' patches again.
        self.step_n += 1

        def bound(a: np.ndarray, b: np.ndarray) -> list[tuple[str, np.ndarray, float]]:
            a[0], a[-1] = 0.0, 0.0
            b[:, 0], b[:, -1] = 0.0, 0.0
            tang, q = self._apply_inflow(a, b)
            self._apply_outflow(a, b, q)
            return tang

        tangential = bound(u_new, v_new)
        # Explicit diffusion, sub-cycled within its stability bound nu dt' / dx^2 <= 0.2.
        subs = max(1, math.ceil(float(nu.max()) * dt / (0.2 * dx * dx)))
        h = dt / subs
        for _ in range(subs):
            up, vp = self._padded(u_new, v_new, tangential)
            lap_u = (
                up[2:, 1:-1] + up[:-2, 1:-1] + up[1:-1, 2:] + up[1:-1, :-2] - 4.0 * up[1:-1, 1:-1]
            )
            lap_v = (
                vp[2:, 1:-1] + vp[:-2, 1:-1] + vp[1:-1, 2:] + vp[1:-1, :-2] - 4.0 * vp[1:-1, 1:-1]
            )
            u_new[1:-1] += (h / (dx * dx)) * nu_u[1:-1] * lap_u
            v_new[:, 1:-1] += (h / (dx * dx)) * nu_v[:, 1:-1] * lap_v
            tangential = bound(u_new, v_new)

        # Projection.
        div = (u_new[1:] - u_new[:-1] + v_new[:, 1:] - v_new[:, :-1]) / dx
        rhs = (div * (dx * dx / dt)).ravel()
        rhs[0] = 0.0
        p = self._lu.solve(rhs).reshape(nx, ny)
        u_new[1:-1] -= dt * (p[1:] - p[:-1]) / dx
        v_new[:, 1:-1] -= dt * (p[:, 1:] - p[:, :-1]) / dx
        self.u, self.v = u_new, v_new

    def divergence(self) -> np.ndarray:
        """Discrete divergence of the current field at cell centres (1/s)."""
        return (self.u[1:] - self.u[:-1] + self.v[:, 1:] - self.v[:, :-1]) / self.dx

    def run(self) -> np.ndarray:
        """Spin up, then record: float32 frames (F, 2, nx + 1, ny + 1); [:, 0, :, :ny] is u,
        [:, 1, :nx, :] is v (the unused corner row and column are 0)."""
        spec = self.spec
        for _ in range(spec.spin_up_frames * spec.steps_per_frame):
            self.step()
        frames = np.zeros((spec.record_frames, 2, self.nx + 1, self.ny + 1), dtype=np.float32)
        for f in range(spec.record_frames):
            frames[f, 0, :, : self.ny] = self.u
            frames[f, 1, : self.nx, :] = self.v
            for _ in range(spec.steps_per_frame):
                self.step()
        return frames


def solve(spec: FlowSpec) -> np.ndarray:
    """The recorded frames of ``spec`` (see ``Solver.run``)."""
    out: np.ndarray = Solver(spec).run()
    return out
