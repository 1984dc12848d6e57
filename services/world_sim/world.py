"""The world core (docs/contracts.md): one run's lab, stepped one 0.5 s control cycle at a time.

Pure: no bus, no clock, no bytes. ``World(request, sim_id)`` builds layout, wind, plume, sensors
and robot bodies from the request and its seed; ``reset()`` spins the plume up and returns the
observations of cycle 0; ``step(commands)`` applies each robot's command for cycle k over the
cycle's physics sub-steps and returns the observations and ground truth of cycle k + 1.

Inside a sub-step (dt = cycle_s / substeps): the plume moves in the wind of time t, the robots
move, the clock advances, then each gas sensor's lag takes the concentration at its robot.
The air (wind and plume) never depends on the robots, so a shell that waits for the commands
may move the next cycle's air first, ``prepare()``; ``step`` then only moves the robots and
senses. The draws are the same either way: the air's streams are its own.

Random streams (services/seeding.py): the world's SeedSequence is split into five children --
wind, plume, gas, anemometer, camera -- so, for instance, the plume of a seed does not depend on
how many robots sample it.

Robots that sent ``done=True`` are parked: they stop, stay in the arena as obstacles, appear in
the camera and the truth, and get no more observations. A dropped robot (liveliness lost) leaves
the arena altogether: it is no longer an obstacle, observed or in the truth.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from protocol import fast
from protocol.base import Point
from protocol.codec import encode, encode_wire
from protocol.messages import (
    Collision,
    Command,
    Observation,
    RobotDropped,
    RobotPose,
    RobotSetup,
    RobotTruth,
    RunEnded,
    RunRequest,
    RunStarted,
    TruthFrame,
)
from protocol.methods import shares_db
from services.misuse import Misuse
from services.seeding import world_seed
from services.world_sim.camera import Camera
from services.world_sim.cfd_wind import CfdWind, build_air
from services.world_sim.layout import Layout, layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.plume import Plume
from services.world_sim.referee import SourceReferee
from services.world_sim.robots import Bodies, Contacts
from services.world_sim.sensed import Sensed
from services.world_sim.sensors import Anemometers, GasSensors, robot_streams
from services.world_sim.wind import WindField

_WIND_CLIP_M_S = 19.9  # the wire's bound on a wind component is 20 m/s
# World.prepare checks ahead whether a cycle is contact-free at top speed for this many robots
# at most (a crowd is rarely free, and the check is O(n^2)).
_CONTACT_AHEAD_MAX_ROBOTS = 16
_WIRE_TRUTH = fast.wire(TruthFrame)
_WIRE_ROBOT_TRUTH = fast.wire(RobotTruth, nested=True)
_WIRE_COLLISION = fast.wire(Collision, nested=True)
F = TypeVar("F")


class World:
    def __init__(self, request: RunRequest, sim_id: str = "sim0", vt_db: str | None = None) -> None:
        """``vt_db`` names the shared VT database of a cVTF run (default: the run's fleet
        memory if it has one, design §6.2, else the run's name)."""
        self.request = request
        self.params = p = WorldParams.from_params(request.world)
        self.layout: Layout = layout_for_field(request.field)
        if 2.0 * p.robot_radius_m > self.layout.grid_pitch_m:
            raise ValueError(
                f"robot_radius_m {p.robot_radius_m} too large: start points are "
                f"{self.layout.grid_pitch_m} m apart"
            )
        n = request.n_robots
        starts, ends = self.layout.robot_points(n, p.robot_radius_m)
        arena = (self.layout.x_m, self.layout.y_m)
        s_wind, s_plume, s_gas, s_anemo, s_cam = world_seed(request.seed).spawn(5)
        self.wind: WindField | CfdWind = build_air(
            request.field, self.layout, p, np.random.default_rng(s_wind)
        )
        self.plume = Plume(
            complex(*self.layout.source),
            self.wind,
            np.random.default_rng(s_plume),
            arena_m=arena,
            release_rate_hz=p.release_rate_hz,
            r0_m=p.puff_r0_m,
            growth_m2_s=p.puff_growth_m2_s,
            sigma_m_sqrt_s=p.rel_dispersion_m_sqrt_s,
            amount_ppm_m3=p.puff_amount_ppm_m3,
            max_puffs=p.max_puffs,
        )
        # One stream per robot (children of the gas, anemometer and camera streams): robot i's
        # noise does not depend on the number of robots.
        self.gas = GasSensors(p, robot_streams(s_gas, n))
        self.anemometers = Anemometers(p, robot_streams(s_anemo, n))
        self.camera = Camera(p, arena, robot_streams(s_cam, n))
        self.bodies = Bodies(
            np.array([complex(*s) for s in starts]),
            np.full(n, self.layout.start_heading_rad),
            radius_m=p.robot_radius_m,
            arena_m=arena,
            v_max_m_s=p.v_max_m_s,
            turn_rate_rad_s=p.turn_rate_rad_s,
            cycle_s=p.cycle_s,
        )
        self.referee = SourceReferee(
            self.layout.source, p.source_radius_m, enumerate(starts), p.cycle_s
        )
        self.ids: list[int] = list(range(n))  # live robots, aligned with the body arrays
        self._home = np.zeros(n, dtype=bool)
        self._conc = np.zeros(n)
        self.dropped: list[int] = []
        self.k = 0
        self._reset_done = False
        self._air_ready = False  # the next cycle's air has moved (``prepare``)
        # ``prepare`` found the next cycle contact-free whatever the commands (at top speed)
        self._free_ahead = False
        self._ended: RunEnded | None = None
        self._truth: TruthFrame | None = None  # the latest ground truth (cycle k), once built
        self._truth_of: _TruthValues | None = None  # what it is built from
        self.started = RunStarted(
            run=request.run,
            sim=sim_id,
            request=request,
            source=Point(x=self.layout.source[0], y=self.layout.source[1]),
            robots=[
                RobotSetup(robot=i, start=Point(x=s[0], y=s[1]), end=Point(x=e[0], y=e[1]))
                for i, (s, e) in enumerate(zip(starts, ends, strict=True))
            ],
            cycle_s=p.cycle_s,
            vt_db=(vt_db or request.memory or request.run) if shares_db(request.method) else None,
        )

    # -- public API ------------------------------------------------------------------------
    @property
    def ended(self) -> RunEnded | None:
        return self._ended

    @property
    def truth(self) -> TruthFrame | None:
        """The ground truth of the latest cycle (None before ``reset``), built on first use:
        the world service sends a cycle's observations before it builds this."""
        if self._truth is None and self._truth_of is not None:
            self._truth = self._truth_of.frame()
        return self._truth

    def truth_bytes(self) -> bytes | None:
        """``encode(self.truth)`` for the bus, built without the models (None before
        ``reset``); the world service sends it after the cycle's observations."""
        if self._truth is None and self._truth_of is not None:
            return self._truth_of.frame_bytes()
        return None if self._truth is None else encode(self._truth)

    @property
    def t_s(self) -> float:
        return self.k * self.params.cycle_s

    @property
    def awaiting(self) -> list[int]:
        """Robots whose command for the current cycle the world needs (live and not parked)."""
        return [r for r, h in zip(self.ids, self._home.tolist(), strict=True) if not h]

    def reset(self) -> list[Observation]:
        """Spin the plume up (robots parked at their start points) and return cycle 0's obs."""
        return self.reset_sensed().observations()

    def reset_sensed(self) -> Sensed:
        """``reset``, returning cycle 0's sensing (services/world_sim/sensed.py)."""
        if self._reset_done:
            raise Misuse("reset() called twice")
        steps = round(self.params.spin_up_s / self.params.dt_s)
        chunk = self.params.substeps
        for start in range(0, steps, chunk):
            self._physics(min(chunk, steps - start), move=False)
        self._reset_done = True
        self.k = 0
        return self._sense(Contacts())

    def step(self, commands: dict[int, Command]) -> tuple[list[Observation], TruthFrame]:
        """Apply cycle k's commands (a missing one keeps the previous); return cycle k + 1."""
        sensed, truth = self.step_sensed(commands)
        return sensed.observations(), truth

    def step_sensed(self, commands: dict[int, Command]) -> tuple[Sensed, TruthFrame]:
        """``step``, returning cycle k + 1's sensing (services/world_sim/sensed.py)."""
        sensed = self.step_observed(commands)
        truth = self.truth
        assert truth is not None
        return sensed, truth

    def step_observed(self, commands: dict[int, Command]) -> Sensed:
        """``step_sensed`` without building the truth frame yet (``truth`` builds it)."""
        if not self._reset_done:
            raise Misuse("step() before reset()")
        if self._ended is not None:
            raise Misuse(
                f"step() of run {self.request.run}, which has ended ({self._ended.reason})"
            )
        index = {r: i for i, r in enumerate(self.ids)}
        for robot, cmd in commands.items():
            if robot not in index:
                raise ValueError(f"robot {robot} is not live in run {self.request.run}")
            i = index[robot]
            if self._home[i]:
                continue
            self.referee.commanded(robot, cmd.v_m_s, cmd.omega_rad_s)
            if cmd.done:
                self._home[i] = True
                self.bodies.command(i, 0.0, 0.0)
            else:
                self.bodies.command(i, cmd.v_m_s, cmd.omega_rad_s)
        self._physics(self.params.substeps, move=True)
        self.k += 1
        sensed = self._sense(self.bodies.take_contacts())
        if self._home.all():
            self._end("all_home")
        elif self.t_s >= self.request.time_limit_s - 1e-9:
            self._end("timeout")
        return sensed

    def prepare(self) -> None:
        """Move the next cycle's air now, before its commands are known (idempotent).

        The plume and the wind do not depend on the robots, so the world service does this
        while the robots think (services/world_sim/run.py) and the cycle's step, once the
        commands are in, has only the robots' motion and the sensing left. Results are
        unchanged: ``step`` moves the same air itself when nothing was prepared.

        It also computes what the sensors' concentrations need of the air alone (the puffs'
        radii, ``Plume.recorded_radii``), draws the next sensing's noise (``RobotNoise``,
        services/world_sim/sensors.py), and, for up to ``_CONTACT_AHEAD_MAX_ROBOTS`` robots,
        checks whether they are contact-free over the cycle at top speed where they stand:
        then they are at any commands, and the step skips its own check (60 us a cycle, true
        in nine cycles of ten of the benches' campaign). Where it is not, the step checks at
        the commanded speeds, as without it: the same motion either way.
        """
        if self._air_ready or not self._reset_done or self._ended is not None:
            return
        self._move_air(self.params.substeps)
        self.plume.recorded_radii()
        self._air_ready = True
        for noise in (self.gas.noise, self.anemometers.noise, self.camera.noise):
            noise.ahead()
        b = self.bodies
        # Not for crowds: the check is O(n^2) (0.4 ms for 256 robots, 10 ms for 1,024) and a
        # crowd is rarely contact-free at top speed, when the step would check again.
        self._free_ahead = len(b) <= _CONTACT_AHEAD_MAX_ROBOTS and b.contact_free(
            self.params.substeps * self.params.dt_s, b.v_max_m_s
        )

    def drop(self, robot: int, reason: str) -> RobotDropped:
        """Remove a robot from the run (its agent is gone); the run goes on without it."""
        if robot not in self.ids:
            raise ValueError(f"robot {robot} is not live in run {self.request.run}")
        i = self.ids.index(robot)
        del self.ids[i]
        self._home = np.delete(self._home, i)
        self._conc = np.delete(self._conc, i)
        self.bodies.remove(i)
        self.gas.remove(i)
        self.anemometers.remove(i)
        self.camera.remove(i)
        self.referee.forget(robot)
        self.dropped.append(robot)
        self._free_ahead = False  # checked for the robots before the drop: check again
        if self._ended is None:
            if not self.ids:
                self._end("no_robots")
            elif self._reset_done and self._home.all():
                self._end("all_home")
        return RobotDropped(run=self.request.run, robot=robot, k=self.k, reason=reason[:4096])

    def abort(self, detail: str, reason: str = "aborted") -> RunEnded:
        """End the run now (an abort request, or an error in the shell)."""
        if self._ended is None:
            self._end(reason, detail)
        assert self._ended is not None
        return self._ended

    # -- internals -------------------------------------------------------------------------
    def _end(self, reason: str, detail: str = "") -> None:
        self._ended = RunEnded(
            run=self.request.run,
            k=self.k,
            t_s=self.t_s,
            reason=reason,  # type: ignore[arg-type]
            detail=detail[:4096],
            dropped=sorted(self.dropped),
        )

    def _physics(self, steps: int, move: bool) -> None:
        """``steps`` physics sub-steps: plume, robots, clock, then the gas sensors' lag.

        The air's sub-steps come first (or were prepared): nothing in them reads the robots.
        The sensors' concentrations of all the steps are computed at the end in one batch, from
        the recorded puffs and the robots' positions of each step (same result, fewer calls).
        """
        dt, b = self.params.dt_s, self.bodies
        if not self._air_ready:
            self._move_air(steps)
        free_ahead = self._free_ahead and steps == self.params.substeps
        self._air_ready = self._free_ahead = False
        if not move:
            traj = np.broadcast_to(b.z, (steps, len(b)))
        elif free_ahead or b.contact_free(steps * dt):
            # The common case: nothing can touch, so the motion of all steps is one array op.
            traj = b.free_trajectory(dt, steps)
        else:
            rows = []
            for _ in range(steps):
                b.step(dt)
                rows.append(b.z)
            traj = np.array(rows)
        conc = self.plume.recorded_concentration(traj)
        self.gas.update_many(conc)
        self._conc = conc[-1]

    def _move_air(self, steps: int) -> None:
        """The air's ``steps`` sub-steps: puffs that left the arena are removed once, before the
        first; each sub-step the plume moves in the wind of its time, then the wind advances,
        and the puffs are recorded for the sensors' concentrations."""
        plume = self.plume
        plume.prune()
        plume.begin_record(steps)
        for _ in range(steps):
            plume.step(prune=False)
            self.wind.advance()
            plume.record()

    def _sense(self, contacts: Contacts) -> Sensed:
        """This cycle's sensing, and what its truth frame is built from. Built with
        ``model_construct`` (no validation: a quarter of a 4-robot run's time otherwise): every
        value is bounded by construction (clipped winds and camera fixes, ADC range, wrapped
        angles, bodies inside the walls), and tests/unit/world_sim/test_world.py validates every
        message of whole runs."""
        run, k, t = self.request.run, self.k, self.t_s
        b = self.bodies
        wind = self.wind.velocity(b.z)
        rel = self.anemometers.read(wind, b.velocity)
        rel_u = np.clip(rel.real, -_WIND_CLIP_M_S, _WIND_CLIP_M_S).tolist()
        rel_v = np.clip(rel.imag, -_WIND_CLIP_M_S, _WIND_CLIP_M_S).tolist()
        gas = self.gas.read().tolist()
        cx, cy, cth, seen = self.camera.frame(b.z, b.theta)
        poses: list[RobotPose | None] = [
            RobotPose.model_construct(robot=r, x=x, y=y, theta=th) if s else None
            for r, x, y, th, s in zip(
                self.ids, cx.tolist(), cy.tolist(), cth.tolist(), seen.tolist(), strict=True
            )
        ]
        sensed = Sensed(
            run=run,
            k=k,
            t_s=t,
            ids=list(self.ids),
            awaited=[not h for h in self._home.tolist()],
            poses=poses,
            gas=gas,
            wind_rel_u=rel_u,
            wind_rel_v=rel_v,
            at_source=[self.referee.judge(r, q) for r, q in zip(self.ids, poses, strict=True)],
        )
        self._truth = None
        self._truth_of = _TruthValues(
            run=run,
            k=k,
            t_s=t,
            ids=list(self.ids),
            z=b.z.copy(),
            theta=b.theta.copy(),
            conc=self._conc.copy(),
            gas=gas,
            wind=wind,
            home=self._home.copy(),
            contacts=contacts,
            n_puffs=self.plume.n,
        )
        return sensed


@dataclass(frozen=True, slots=True)
class _TruthValues:
    """A cycle's ground truth as the world had it, before it is made a ``TruthFrame``."""

    run: str
    k: int
    t_s: float
    ids: list[int]
    z: np.ndarray  # complex positions, aligned with ids
    theta: np.ndarray
    conc: np.ndarray
    gas: list[int]
    wind: np.ndarray  # complex wind at each robot
    home: np.ndarray
    contacts: Contacts
    n_puffs: int

    def frame(self) -> TruthFrame:
        return self._built(
            TruthFrame.model_construct, RobotTruth.model_construct, Collision.model_construct
        )

    def frame_bytes(self) -> bytes:
        """``encode(self.frame())``, built as protocol/fast.py's wire Structs, no model made."""
        return encode_wire(self._built(_WIRE_TRUTH, _WIRE_ROBOT_TRUTH, _WIRE_COLLISION))

    def _built(
        self, frame: Callable[..., F], robot: Callable[..., Any], collision: Callable[..., Any]
    ) -> F:
        """The frame made by ``frame`` from parts made by ``robot`` and ``collision`` (the
        models' ``model_construct``, or the wire Structs: the same keywords)."""
        ids, z, contacts = self.ids, self.z, self.contacts
        wu = np.clip(self.wind.real, -_WIND_CLIP_M_S, _WIND_CLIP_M_S).tolist()
        wv = np.clip(self.wind.imag, -_WIND_CLIP_M_S, _WIND_CLIP_M_S).tolist()
        return frame(
            run=self.run,
            k=self.k,
            t_s=self.t_s,
            robots=[
                robot(
                    robot=r,
                    x=float(z[i].real),
                    y=float(z[i].imag),
                    theta=float(self.theta[i]),
                    conc=max(float(self.conc[i]), 0.0),
                    gas=self.gas[i],
                    wind_u=wu[i],
                    wind_v=wv[i],
                    home=bool(self.home[i]),
                )
                for i, r in enumerate(ids)
            ],
            # The wire holds 1024 contacts a cycle; more happen only in crowds of hundreds.
            collisions=(
                [
                    collision(a=ids[i], b=ids[j], x=float(p.real), y=float(p.imag))
                    for (i, j), p in sorted(contacts.pairs.items())
                ]
                + [
                    collision(a=ids[i], b=None, x=float(p.real), y=float(p.imag))
                    for i, p in sorted(contacts.walls.items())
                ]
            )[:1024],
            n_puffs=min(self.n_puffs, 10_000_000),
        )


def heading_error(a: float, b: float) -> float:
    """Wrapped difference a - b in (-pi, pi]."""
    return math.remainder(a - b, 2.0 * math.pi)
