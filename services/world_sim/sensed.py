"""What the world sensed in one cycle, before it is cut into messages.

``World.step_sensed`` returns a ``Sensed``: the camera frame (one fix or None per live robot) and
each awaited robot's gas and anemometer reading. The run shell sends it either way the agents
listen (protocol/batch.py): ``batch()`` is the whole fleet's cycle in one ``ObservationBatch``
(the frame once: O(n)); ``observation(robot)`` is one robot's ``Observation`` with every other
fix (O(n) each, O(n^2) for the fleet), built only for robots that listen per robot.
``observations()`` is every awaited robot's, as ``World.step`` has always returned them.

Built with ``model_construct`` (no validation): every value is bounded by construction (clipped
winds and camera fixes, ADC range, wrapped angles), and tests/unit/world_sim/test_world.py
validates every message of whole runs. ``batch_bytes`` is ``encode(batch(...))`` for the bus,
built as protocol/fast.py's wire Structs without the models: the same bytes, a fraction of the
Python (docs/performance.md, section 8.5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from protocol import fast
from protocol.batch import ObservationBatch, RobotReading
from protocol.codec import encode_wire
from protocol.messages import Observation, RobotPose

_BATCH = fast.wire(ObservationBatch)
_POSE = fast.wire(RobotPose, nested=True)
_READING = fast.wire(RobotReading, nested=True)
B = TypeVar("B")


@dataclass(frozen=True, slots=True)
class Sensed:
    run: str
    k: int
    t_s: float
    ids: list[int]  # live robots, in the world's order
    awaited: list[bool]  # per live robot: observed this cycle (not parked at home)
    poses: list[RobotPose | None]  # per live robot: its camera fix (None: missed)
    gas: list[float]  # per live robot
    wind_rel_u: list[float]
    wind_rel_v: list[float]
    at_source: list[bool]  # per live robot: the referee's call (services/world_sim/referee.py)

    @property
    def robots(self) -> list[int]:
        """The robots observed this cycle (those the world awaits a command from)."""
        return [r for r, a in zip(self.ids, self.awaited, strict=True) if a]

    def _seen(self) -> list[RobotPose]:
        return [q for q in self.poses if q is not None]

    def _obs(self, i: int, others: list[RobotPose]) -> Observation:
        return Observation.model_construct(
            run=self.run,
            robot=self.ids[i],
            k=self.k,
            t_s=self.t_s,
            gas=self.gas[i],
            wind_rel_u=self.wind_rel_u[i],
            wind_rel_v=self.wind_rel_v[i],
            own=self.poses[i],
            others=others,
            at_source=self.at_source[i],
        )

    def observations(self) -> list[Observation]:
        """Every awaited robot's ``Observation`` (its own fix apart, every other fix listed)."""
        seen = self._seen()
        out, j = [], 0  # j: where robot i's own fix sits in ``seen``
        for i, a in enumerate(self.awaited):
            own = self.poses[i] is not None
            if a:
                others = seen[:j] + seen[j + 1 :] if own else seen[:]
                out.append(self._obs(i, others))
            j += own
        return out

    def observation(self, robot: int) -> Observation:
        """One robot's ``Observation`` (ValueError if it is not observed this cycle)."""
        i = self.ids.index(robot) if robot in self.ids else -1
        if i < 0 or not self.awaited[i]:
            raise ValueError(f"robot {robot} is not observed in cycle {self.k} of {self.run}")
        return self._obs(i, [q for q in self._seen() if q.robot != robot])

    def batch(self, robots: set[int] | None = None) -> ObservationBatch:
        """The whole cycle in one message: the frame once, the readings of the awaited robots
        (of those in ``robots`` only, if given)."""
        return self._batch(
            ObservationBatch.model_construct, lambda q: q, RobotReading.model_construct, robots
        )

    def batch_bytes(self, robots: set[int] | None = None) -> bytes:
        """``encode(self.batch(robots))``, without building the models."""
        return encode_wire(self._batch(_BATCH, _wire_pose, _READING, robots))

    def _batch(
        self,
        batch: Callable[..., B],
        pose: Callable[[RobotPose], Any],
        reading: Callable[..., Any],
        robots: set[int] | None,
    ) -> B:
        """The batch made by ``batch`` from each fix through ``pose`` and readings made by
        ``reading`` (the models, or the wire Structs: the same keywords)."""
        return batch(
            run=self.run,
            k=self.k,
            t_s=self.t_s,
            poses=[pose(q) for q in self._seen()],
            readings=[
                reading(
                    robot=r,
                    gas=self.gas[i],
                    wind_rel_u=self.wind_rel_u[i],
                    wind_rel_v=self.wind_rel_v[i],
                    at_source=self.at_source[i],
                )
                for i, (r, a) in enumerate(zip(self.ids, self.awaited, strict=True))
                if a and (robots is None or r in robots)
            ],
        )


def _wire_pose(q: RobotPose) -> Any:
    return _POSE(robot=q.robot, x=q.x, y=q.y, theta=q.theta)
