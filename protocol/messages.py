"""Messages of the simulation, control and tracking channels.

Channels and who speaks on them (keys in ``protocol.keys``):

- ``run/<run>/start`` (query, answered by a world simulator): ``RunRequest`` -> ``RunAccepted`` | ``ErrorReply``
- ``run/<run>/abort`` (query): ``AbortRun`` -> ``RunEnded`` | ``ErrorReply``
- ``run/<run>/announce`` (pub, simulator): ``RunStarted``, the source included (tracker, viewer)
- ``run/<run>/brief`` (pub, simulator): ``RunStarted`` without the source -- robot agents join on it
- ``run/<run>/robot/<i>/obs`` (pub, simulator, every cycle): ``Observation``
- ``run/<run>/robot/<i>/cmd`` (pub, robot agent, answer to every observation): ``Command``
- ``run/<run>/robot/<i>/event`` (pub, robot agent): ``BehaviourEvent`` | ``TrackOutRecord``
  | ``RobotFinished`` (the robot's last message of a run)
- ``run/<run>/truth`` (pub, simulator, every cycle): ``TruthFrame`` | ``RobotDropped``
- ``run/<run>/end`` (pub, simulator): ``RunEnded``
- ``run/<run>/fleet/obs`` and ``run/<run>/host/<host>/cmd``: the batched cycle (protocol/batch.py)

Units: metres, seconds, radians (counter-clockwise from +x, design §2), m/s, rad/s.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from protocol.base import (
    Angle,
    Cycle,
    Finite,
    Message,
    Name,
    NonNeg,
    Point,
    RobotId,
    Text,
    WindComponent,
    X,
    Y,
)
from protocol.methods import BuiltinMethod, MethodName

Field_ = Literal["M", "S", "N"]
# The built-in method names (typing); a message carries any ``MethodName`` (plug-ins included),
# checked against the registry where a run starts (protocol.methods).
Method = BuiltinMethod
Clock = Literal["lockstep", "realtime"]
Behaviour = Literal["wait", "track_in", "track_out", "reacquire", "home", "done"]
# A parameter value set per run (design §3.6 and world parameters): plain scalars only.
ParamValue = bool | int | float | str
Params = Annotated[dict[Name, ParamValue], Field(max_length=256)]
# The largest fleet of one run (robots 0..MAX_FLEET-1); every per-robot list is bounded by it.
MAX_FLEET = 1024


class RobotPose(Message):
    """A camera fix of one robot (the camera may miss a frame: then the robot is absent)."""

    kind: Literal["pose"] = "pose"
    robot: RobotId
    x: X
    y: Y
    theta: Angle


# -- run control --------------------------------------------------------------------------


class RunRequest(Message):
    """Ask a world simulator to run one named run."""

    kind: Literal["run_request"] = "run_request"
    run: Name
    field: Field_
    method: MethodName
    n_robots: Annotated[int, Field(ge=1, le=MAX_FLEET)] = 4
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    clock: Clock = "lockstep"
    time_limit_s: Annotated[float, Field(gt=0.0, le=86_400.0)] = 600.0
    params: Params = Field(default_factory=dict)  # robot-agent parameters (design §3.6)
    world: Params = Field(default_factory=dict)  # world parameters (design §4)
    # Fleet memory (design §6.2): the run is run ``memory_index`` of a sequence whose VT
    # databases are named after ``memory`` and kept from run to run (None: fresh databases).
    memory: Name | None = None
    memory_index: Annotated[int, Field(ge=0, le=1_000_000)] = 0
    # Lock-step only: at most this many simulated seconds per wall second, so a person can
    # watch (docs/viewer.md); None runs as fast as the commands come. Results do not depend on it.
    pace: Annotated[float, Field(gt=0.0, le=1000.0)] | None = None


class RunAccepted(Message):
    kind: Literal["run_accepted"] = "run_accepted"
    run: Name
    sim: Name


class RobotSetup(Message):
    """What a robot is told about its run: where it starts, where it parks."""

    kind: Literal["robot_setup"] = "robot_setup"
    robot: RobotId
    start: Point
    end: Point


class RunStarted(Message):
    """Announced by the simulator once the plume has spun up; agents join on it.

    ``source`` is where the ethanol source stands: the simulator's announcement
    (``run/<run>/announce``) carries it for the tracker, the viewer and the ROS 2 gateway. What the
    robots are told (``run/<run>/brief``, ``briefing()``) leaves it out, as no real robot knows
    where the source is: the world's referee tells each robot when it has found it
    (``Observation.at_source``, docs/design.md §3.3)."""

    kind: Literal["run_started"] = "run_started"
    run: Name
    sim: Name
    request: RunRequest
    source: Point | None
    robots: Annotated[list[RobotSetup], Field(max_length=MAX_FLEET)]
    cycle_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.5
    vt_db: Name | None = None  # shared database of a cVTF run

    def briefing(self) -> RunStarted:
        """What the robots are told: all of it but the source."""
        return self.model_copy(update={"source": None})

    @property
    def source_at(self) -> Point:
        """The source, for those who are told it (ValueError on a robot's briefing)."""
        if self.source is None:
            raise ValueError(f"run {self.run}: a briefing does not say where the source is")
        return self.source


class AbortRun(Message):
    kind: Literal["abort_run"] = "abort_run"
    run: Name
    reason: Text = "aborted by request"


class RunEnded(Message):
    kind: Literal["run_ended"] = "run_ended"
    run: Name
    k: Cycle
    t_s: NonNeg
    reason: Literal["all_home", "timeout", "aborted", "no_robots", "error"]
    detail: Text = ""
    dropped: Annotated[list[RobotId], Field(max_length=MAX_FLEET)] = Field(default_factory=list)


class ErrorReply(Message):
    """A refusal, as a query reply or on an event channel; never a crash."""

    kind: Literal["error"] = "error"
    code: Name
    message: Text


# -- the control cycle --------------------------------------------------------------------


class Observation(Message):
    """What robot ``robot`` senses in cycle ``k`` (design §4, sensors).

    ``wind_rel_*`` is the anemometer's reading of wind relative to the moving robot, in the world
    frame (relative wind = wind - robot velocity, design §3.2). ``own`` is None when the camera missed
    this robot's frame; ``others`` holds the camera fixes of the other robots it did see.
    """

    kind: Literal["obs"] = "obs"
    run: Name
    robot: RobotId
    k: Cycle
    t_s: NonNeg
    gas: Finite  # sensor reading after the ADC (arbitrary units, larger = more ethanol)
    wind_rel_u: WindComponent
    wind_rel_v: WindComponent
    own: RobotPose | None
    others: Annotated[list[RobotPose], Field(max_length=MAX_FLEET)] = Field(default_factory=list)
    # The referee's word (the lab's tracker, not a sensor): this robot is within the source
    # radius (docs/design.md §3.3). A robot knows it has found the source only from this.
    at_source: bool = False


class Command(Message):
    """The robot's unicycle command for cycle ``k``: held for one cycle, clipped by the world."""

    kind: Literal["cmd"] = "cmd"
    run: Name
    robot: RobotId
    k: Cycle
    v_m_s: Annotated[float, Field(ge=-1.0, le=1.0)]
    omega_rad_s: Annotated[float, Field(ge=-50.0, le=50.0)]
    # True once the robot is parked at its end point and wants no more observations.
    done: bool = False


class RobotTruth(Message):
    kind: Literal["robot_truth"] = "robot_truth"
    robot: RobotId
    x: X
    y: Y
    theta: Angle
    conc: NonNeg  # true concentration at the sensor (model units)
    gas: Finite  # what the sensor read
    wind_u: WindComponent  # true wind at the robot
    wind_v: WindComponent
    home: bool = False


class Collision(Message):
    kind: Literal["collision"] = "collision"
    a: RobotId
    b: RobotId | None = None  # None: a wall
    x: X
    y: Y


class TruthFrame(Message):
    """Ground truth of one cycle, for the tracker's metrics and plots."""

    kind: Literal["truth"] = "truth"
    run: Name
    k: Cycle
    t_s: NonNeg
    robots: Annotated[list[RobotTruth], Field(max_length=MAX_FLEET)]
    collisions: Annotated[list[Collision], Field(max_length=1024)] = Field(default_factory=list)
    n_puffs: Annotated[int, Field(ge=0, le=10_000_000)] = 0


class RobotDropped(Message):
    kind: Literal["robot_dropped"] = "robot_dropped"
    run: Name
    robot: RobotId
    k: Cycle
    reason: Text


# -- robot events -------------------------------------------------------------------------


class BehaviourEvent(Message):
    kind: Literal["behaviour"] = "behaviour"
    run: Name
    robot: RobotId
    k: Cycle
    t_s: NonNeg
    old: Behaviour
    new: Behaviour
    x: X
    y: Y
    t_l: Annotated[int, Field(ge=0, le=10_000_000)]


class RobotFinished(Message):
    """The agent of ``robot`` has published every record of the run (its cut Track-Out, if any,
    came before this on the same key): the tracker may close the run once every robot not
    dropped has said so, instead of waiting its grace period. Optional: a run without these
    closes after the grace period as before."""

    kind: Literal["robot_finished"] = "robot_finished"
    run: Name
    robot: RobotId
    k: Cycle


class TrackOutRecord(Message):
    """One Track-Out, start to end (design §3.3 to 3.5); the tracker's metrics are built from these.

    ``t_l`` is the T_L reached at the end (4..lambda for a success). ``bias_rad`` is the bias the
    method chose (VTF: fixed for the Track-Out; BUS/rBUS: the mean of the per-cycle biases, with
    ``sign_flips`` counting how often Eq. 1's sign changed). ``branch`` says who chose it.
    """

    kind: Literal["trackout"] = "trackout"
    run: Name
    robot: RobotId
    index: Annotated[int, Field(ge=0, le=10_000_000)]
    method: MethodName
    k_start: Cycle
    k_end: Cycle
    outcome: Literal["success", "failure", "cut"]  # cut: the run ended first
    t_l: Annotated[int, Field(ge=0, le=10_000_000)]
    bias_rad: Angle
    branch: Literal["greedy", "explore", "random", "fixed", "stay"]
    sign_flips: Annotated[int, Field(ge=0, le=10_000_000)] = 0
    start: Point
    end: Point
    # Distances to the source at the Track-Out's start and end: filled in by whoever knows the
    # source (the tracker, services/tracker/metrics.py ``with_source_distances``); None as the
    # robot sends it, since a robot does not know where the source is.
    source_dist_start_m: NonNeg | None = None
    source_dist_end_m: NonNeg | None = None
    psi_l_rad: Angle  # averaged wind direction (downwind) at the last detection point
    n_nearby: Annotated[int, Field(ge=0, le=10_000_000)] = 0
    q_chosen: Finite = 0.0
    stored: bool = False  # a VT was pushed into the database for it
