"""One message per agent process and cycle: the fleet's observations and a host's commands.

A process that hosts many robots would otherwise take one ``Observation`` per robot per cycle,
each listing every other robot's camera fix (a cycle's wire content grows as n^2), and send one
``Command`` per robot. With batches (docs/contracts.md, "Batched cycle"):

- ``run/<run>/fleet/obs`` (pub, simulator, every cycle): ``ObservationBatch`` -- the cycle's
  camera frame once and every awaited robot's own reading. Robot i's ``Observation`` is
  ``batch.observation(i)``: ``own`` its pose in ``poses`` (None if the camera missed it),
  ``others`` the rest of ``poses`` in order. Same content as the per-robot message.
- ``run/<run>/host/<host>/cmd`` (pub, one robot-agent process): ``CommandBatch`` -- that
  process's commands for cycle ``k`` (a re-sent batch gets the same commands again).

The per-robot ``obs`` and ``cmd`` messages stay: a simulator sends each robot's ``Observation``
only while a subscriber on its per-robot key exists, and takes commands from both channels.

- ``run/<run>/truth`` (pub, simulator): besides a single ``TruthFrame``, a ``TruthBatch`` -- the
  encoded frames of consecutive cycles of a lock-step run that steps faster than its watchers
  need, in cycle order (docs/contracts.md, "Truth in batches"). One publication and one wake-up
  of each watcher for many cycles, off the cycles' critical path.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from protocol.base import Cycle, Finite, Message, Name, NonNeg, RobotId, WindComponent
from protocol.codec import decode
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import (
    MAX_FLEET,
    Command,
    Observation,
    RobotDropped,
    RobotPose,
    TruthFrame,
)


class RobotReading(Message):
    """One robot's own sensing in a cycle: its share of an ``ObservationBatch`` (units as in
    ``Observation``)."""

    kind: Literal["reading"] = "reading"
    robot: RobotId
    gas: Finite
    wind_rel_u: WindComponent
    wind_rel_v: WindComponent
    at_source: bool = False  # the referee's word, as in ``Observation``


class ObservationBatch(Message):
    """Cycle ``k``'s observations of the whole fleet: the camera frame (``poses``, the fixes of
    every robot the camera saw, parked ones included) once, and ``readings`` of the robots the
    simulator awaits a command from."""

    kind: Literal["obs_batch"] = "obs_batch"
    run: Name
    k: Cycle
    t_s: NonNeg
    poses: Annotated[list[RobotPose], Field(max_length=MAX_FLEET)]
    readings: Annotated[list[RobotReading], Field(max_length=MAX_FLEET)]

    def observation(self, robot: int, *, with_others: bool = True) -> Observation:
        """Robot ``robot``'s ``Observation`` (ValueError if it has no reading here).

        ``with_others=False`` leaves ``others`` empty: for an agent that takes the other
        robots from the frame once per process (services/robot_agent/tracks.py).
        """
        reading = next((r for r in self.readings if r.robot == robot), None)
        if reading is None:
            raise ValueError(f"robot {robot} has no reading in cycle {self.k} of {self.run}")
        own = next((p for p in self.poses if p.robot == robot), None)
        others = [p for p in self.poses if p.robot != robot] if with_others else []
        return Observation.model_construct(
            run=self.run,
            robot=robot,
            k=self.k,
            t_s=self.t_s,
            gas=reading.gas,
            wind_rel_u=reading.wind_rel_u,
            wind_rel_v=reading.wind_rel_v,
            own=own,
            others=others,
            at_source=reading.at_source,
        )


class CommandBatch(Message):
    """One robot-agent process's commands for cycle ``k`` (each checked as a per-robot one)."""

    kind: Literal["cmd_batch"] = "cmd_batch"
    run: Name
    k: Cycle
    commands: Annotated[list[Command], Field(max_length=MAX_FLEET)]


# Frames in one TruthBatch: the simulator sends at most 16 (services/world_sim/truth_batch.py);
# the bound leaves room for another sender, and with the payload cap keeps a batch small.
MAX_BATCH_FRAMES = 64


class TruthBatch(Message):
    """Consecutive ``TruthFrame``s of ``run``, each as its own encoded bytes, in cycle order.

    The frames stay encoded so that a receiver that keeps them as they came (the tracker,
    docs/tracker.md) takes each one's bytes without re-encoding; each is checked as a
    ``TruthFrame`` of ``run`` when it is read, as if it had come alone."""

    kind: Literal["truth_batch"] = "truth_batch"
    run: Name
    frames: Annotated[list[bytes], Field(min_length=1, max_length=MAX_BATCH_FRAMES)]


# What one publication on ``run/<run>/truth`` may be.
TRUTH_KINDS = (TruthFrame, RobotDropped, TruthBatch)


def truth_frames(msg: TruthFrame | RobotDropped | TruthBatch) -> list[TruthFrame | RobotDropped]:
    """What one publication on ``run/<run>/truth`` carries, in order: a ``TruthFrame`` or a
    ``RobotDropped`` alone, or a ``TruthBatch``'s frames, each decoded and checked as a
    TruthFrame of the batch's run (``ProtocolError`` for anything else, as ``decode``)."""
    if not isinstance(msg, TruthBatch):
        return [msg]
    out: list[TruthFrame | RobotDropped] = []
    for raw in msg.frames:
        frame = decode(raw, [TruthFrame])
        if frame.run != msg.run:
            raise ProtocolError(
                ErrorCode.WRONG_CHANNEL, f"a frame of {frame.run} in a batch of {msg.run}"
            )
        out.append(frame)
    return out
