"""A lab of real (or emulated) robots, and the agents' observations built from their topics.

Pure: the lab TOML's model and the observation rule the lab bridge (``lab_bridge.py``) applies
each cycle. The TOML (docs/ros2.md)::

    [lab]
    sim = "lab0"            # the name the bridge answers run starts as
    arena = [7.0, 5.0]      # metres: x along the long side (design §2)
    source = [1.0, 2.5]     # where the ethanol source stands (told to no robot)
    source_radius_m = 0.45  # the referee's call: this close, a robot has found the source
    cycle_s = 0.5           # the agents' cycle (2 Hz)
    stale_pose_s = 1.0      # a pose older than this is a missed camera frame (own = None)
    lease_s = 5.0           # a robot with no pose for this long is dropped from the run
    domain = 0              # ROS domain id
    namespace = "/cpt"      # the robots' topics are <namespace>/robot<id>/pose ...

    [[robots]]
    id = 0
    start = [6.2, 1.0]
    end = [6.6, 0.6]
    # pose = "robot0/pose"; gas = "robot0/gas"; anemometer = "robot0/anemometer";
    # cmd_vel = "robot0/cmd_vel"   (topic names, relative to the namespace; these defaults)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.batch import ObservationBatch, RobotReading
from protocol.messages import Observation, RobotPose, RobotTruth
from services.ros2 import typestore as ts
from services.ros2.topics import Topic, anemometer_topic, cmd_vel_topic, gas_topic, pose_topic


@dataclass(frozen=True)
class LabRobot:
    id: int
    start: tuple[float, float]
    end: tuple[float, float]
    pose: Topic
    gas: Topic
    anemometer: Topic
    cmd_vel: Topic


@dataclass(frozen=True)
class Lab:
    sim: str
    arena: tuple[float, float]
    source: tuple[float, float]
    robots: tuple[LabRobot, ...]
    cycle_s: float = 0.5
    stale_pose_s: float = 1.0
    lease_s: float = 5.0
    domain: int = 0
    namespace: str = "/cpt"
    source_radius_m: float = 0.45


def _pair(value: Any, what: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2):
        raise ValueError(f"{what} must be [x, y], not {value!r}")
    return float(value[0]), float(value[1])


def parse_lab(data: dict[str, Any]) -> Lab:
    """The lab of a parsed TOML document; ``ValueError`` naming what is wrong."""
    lab = data.get("lab")
    if not isinstance(lab, dict):
        raise ValueError("a lab file needs a [lab] table")
    robots = []
    for r in data.get("robots", []):
        rid = int(r["id"])
        robots.append(
            LabRobot(
                id=rid,
                start=_pair(r.get("start"), f"robot {rid} start"),
                end=_pair(r.get("end"), f"robot {rid} end"),
                pose=_named(pose_topic(rid), r.get("pose")),
                gas=_named(gas_topic(rid), r.get("gas")),
                anemometer=_named(anemometer_topic(rid), r.get("anemometer")),
                cmd_vel=_named(cmd_vel_topic(rid), r.get("cmd_vel")),
            )
        )
    if not robots:
        raise ValueError("a lab needs at least one [[robots]] entry")
    ids = [r.id for r in robots]
    if sorted(ids) != list(range(len(ids))):
        raise ValueError(f"robot ids must be 0..{len(ids) - 1}, not {ids}")
    return Lab(
        sim=str(lab.get("sim", "lab0")),
        arena=_pair(lab.get("arena"), "arena"),
        source=_pair(lab.get("source"), "source"),
        robots=tuple(sorted(robots, key=lambda r: r.id)),
        cycle_s=float(lab.get("cycle_s", 0.5)),
        stale_pose_s=float(lab.get("stale_pose_s", 1.0)),
        lease_s=float(lab.get("lease_s", 5.0)),
        domain=int(lab.get("domain", 0)),
        namespace=str(lab.get("namespace", "/cpt")),
        source_radius_m=float(lab.get("source_radius_m", 0.45)),
    )


def _named(default: Topic, name: Any) -> Topic:
    return default if name is None else Topic(str(name), default.ros_type, default.qos)


def load_lab(path: Path) -> Lab:
    return parse_lab(tomllib.loads(path.read_text("utf-8")))


def lab_toml(lab: Lab) -> str:
    """``lab`` as the TOML ``load_lab`` reads (the emulated fleet writes its own)."""
    lines = [
        "[lab]",
        f'sim = "{lab.sim}"',
        f"arena = [{lab.arena[0]}, {lab.arena[1]}]",
        f"source = [{lab.source[0]}, {lab.source[1]}]",
        f"cycle_s = {lab.cycle_s}",
        f"stale_pose_s = {lab.stale_pose_s}",
        f"lease_s = {lab.lease_s}",
        f"domain = {lab.domain}",
        f'namespace = "{lab.namespace}"',
        f"source_radius_m = {lab.source_radius_m}",
    ]
    for r in lab.robots:
        lines += [
            "",
            "[[robots]]",
            f"id = {r.id}",
            f"start = [{r.start[0]}, {r.start[1]}]",
            f"end = [{r.end[0]}, {r.end[1]}]",
        ]
    return "\n".join(lines) + "\n"


# -- the robots' newest readings -----------------------------------------------------------


@dataclass
class Readings:
    """What the bridge last heard from one robot, with when (the bridge's monotonic clock)."""

    pose: tuple[float, float, float] | None = None
    pose_at_s: float = -math.inf
    gas: float | None = None
    wind_rel: tuple[float, float] | None = None  # world frame (design §3.2)
    heard_at_s: float = -math.inf  # any topic
    anemometer_raw: Any = field(default=None, repr=False)

    def on_pose(self, msg: Any, now_s: float) -> None:
        p = msg.pose
        self.pose = (float(p.position.x), float(p.position.y), ts.yaw_of(p.orientation))
        self.pose_at_s = self.heard_at_s = now_s
        if self.anemometer_raw is not None:  # re-read the wind in the new heading
            self._wind()

    def on_gas(self, msg: Any, now_s: float) -> None:
        self.gas = float(msg.raw)
        self.heard_at_s = now_s

    def on_anemometer(self, msg: Any, now_s: float) -> None:
        self.anemometer_raw = msg
        self.heard_at_s = now_s
        self._wind()

    def _wind(self) -> None:
        from services.ros2.topics import wind_rel_of

        theta = self.pose[2] if self.pose is not None else 0.0
        self.wind_rel = wind_rel_of(self.anemometer_raw, theta)


def _clamp(v: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, v))


def fix_of(lab: Lab, robot: int, readings: dict[int, Readings], now_s: float) -> RobotPose | None:
    """The camera fix of ``robot`` now: its newest pose, clamped into the arena, whose walls no
    robot passes; None if older than ``stale_pose_s`` (a frame the camera missed, design §4)."""
    rd = readings.get(robot)
    if rd is None or rd.pose is None or now_s - rd.pose_at_s > lab.stale_pose_s:
        return None
    x, y, theta = rd.pose
    return RobotPose(
        robot=robot,
        x=_clamp(x, 0.0, lab.arena[0]),
        y=_clamp(y, 0.0, lab.arena[1]),
        theta=math.atan2(math.sin(theta), math.cos(theta)),
    )


def observation(
    lab: Lab,
    run: str,
    robot: int,
    k: int,
    readings: dict[int, Readings],
    now_s: float,
    at_source: bool = False,
) -> Observation:
    """Robot ``robot``'s observation of cycle ``k`` from the newest readings.

    A stale pose counts as a frame the camera missed (``own`` None, and the robot absent from
    the others' ``others``, ``fix_of``), as the simulated camera's misses do; gas and wind are
    the newest readings however late (none yet: 0, as a sensor at rest). ``at_source``: the
    referee's call (services/world_sim/referee.py), which the bridge makes.
    """
    me = readings.get(robot, Readings())
    u, v = me.wind_rel or (0.0, 0.0)
    others = [p for r in readings if r != robot and (p := fix_of(lab, r, readings, now_s))]
    return Observation(
        run=run,
        robot=robot,
        k=k,
        t_s=k * lab.cycle_s,
        gas=me.gas if me.gas is not None else 0.0,
        wind_rel_u=_clamp(u, -20.0, 20.0),
        wind_rel_v=_clamp(v, -20.0, 20.0),
        own=fix_of(lab, robot, readings, now_s),
        others=others,
        at_source=at_source,
    )


def observation_batch(
    lab: Lab,
    run: str,
    k: int,
    robots: list[int],
    readings: dict[int, Readings],
    now_s: float,
    at_source: frozenset[int] = frozenset(),
) -> ObservationBatch:
    """The same observations of ``robots`` as one batch (the agents' batched cycle): the camera
    frame is every fresh pose, the readings are each robot's own (``at_source``: the robots the
    referee calls at the source)."""
    obs = [observation(lab, run, r, k, readings, now_s, r in at_source) for r in robots]
    poses = {o.own.robot: o.own for o in obs if o.own is not None}
    for o in obs:
        for p in o.others:
            poses.setdefault(p.robot, p)
    return ObservationBatch(
        run=run,
        k=k,
        t_s=k * lab.cycle_s,
        poses=[poses[r] for r in sorted(poses)],
        readings=[
            RobotReading(
                robot=o.robot,
                gas=o.gas,
                wind_rel_u=o.wind_rel_u,
                wind_rel_v=o.wind_rel_v,
                at_source=o.at_source,
            )
            for o in obs
        ],
    )


def tracked(lab: Lab, robot: int, rd: Readings, home: bool) -> RobotTruth | None:
    """What the tracker records of ``robot`` this cycle: its tracked pose (None before any)."""
    if rd.pose is None:
        return None
    x, y, theta = rd.pose
    u, v = rd.wind_rel or (0.0, 0.0)
    return RobotTruth(
        robot=robot,
        x=_clamp(x, 0.0, lab.arena[0]),
        y=_clamp(y, 0.0, lab.arena[1]),
        theta=math.atan2(math.sin(theta), math.cos(theta)),
        conc=0.0,  # no ground truth of the plume in a real lab
        gas=rd.gas if rd.gas is not None else 0.0,
        wind_u=_clamp(u, -20.0, 20.0),  # the anemometer's relative reading: no truth either
        wind_v=_clamp(v, -20.0, 20.0),
        home=home,
    )
