"""The ROS 2 topics of a run and how our quantities become their messages (docs/ros2.md).

Names are relative to the node's namespace (``/<root>``, default ``/cpt``) except ``/tf``.
QoS follows ROS 2's conventions: sensor streams (pose, gas, anemometer) best effort, keep last 5
(rclcpp's sensor-data profile); commands, behaviour and markers reliable, keep last 10; ``/tf``
reliable, keep last 100 (tf2's broadcaster). Frames: ``map`` is the arena (design §2's world
frame, z up), ``robot<i>/base_link`` a robot (x forward); ``/tf`` carries map -> base_link.

Everything here is pure: the gateway (live) and the rosbag export (a recorded run) both call it,
the first with wall-clock stamps, the second with the run's simulated time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from protocol.scene import PlumeFrame
from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import DEFAULT, SENSOR_DATA, QoS

MAP = "map"
TF_QOS = QoS(depth=100)
OUTCOME_RGB = {"success": "#2ca02c", "failure": "#d62728", "cut": "#8c8c8c"}
PLUME_RGB = "#e6550d"


@dataclass(frozen=True)
class Topic:
    name: str  # relative to the node's namespace, or absolute
    ros_type: str
    qos: QoS


def base_link(robot: int | str) -> str:
    return f"robot{robot}/base_link"


def pose_topic(robot: int | str) -> Topic:
    return Topic(f"robot{robot}/pose", ts.POSE, SENSOR_DATA)


def gas_topic(robot: int | str) -> Topic:
    return Topic(f"robot{robot}/gas", ts.GAS, SENSOR_DATA)


def anemometer_topic(robot: int | str) -> Topic:
    return Topic(f"robot{robot}/anemometer", ts.ANEMOMETER, SENSOR_DATA)


def cmd_vel_topic(robot: int | str) -> Topic:
    return Topic(f"robot{robot}/cmd_vel", ts.TWIST, DEFAULT)


def behaviour_topic(robot: int | str) -> Topic:
    return Topic(f"robot{robot}/behaviour", ts.STRING, DEFAULT)


TF_TOPIC = Topic("/tf", ts.TF, TF_QOS)
MARKERS_TOPIC = Topic("markers", ts.MARKERS, DEFAULT)


def robot_topics(robot: int | str) -> list[Topic]:
    return [
        pose_topic(robot),
        gas_topic(robot),
        anemometer_topic(robot),
        cmd_vel_topic(robot),
        behaviour_topic(robot),
    ]


def fleet_topics(n_robots: int, *, robots_own: bool = True) -> list[Topic]:
    """The gateway's topics. ``robots_own=False`` leaves out the topics real robots publish or
    subscribe to themselves (pose, gas, anemometer, cmd_vel): in a lab they are the robots'
    and the lab bridge's, and the gateway would echo them back."""
    out = [TF_TOPIC, MARKERS_TOPIC]
    for i in range(n_robots):
        out.extend(robot_topics(i) if robots_own else [behaviour_topic(i)])
    return out


# -- messages ---------------------------------------------------------------------------------


def wrap(angle: float) -> float:
    """``angle`` in (-pi, pi] (design §2)."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def anemometer_reading(
    robot: int | str, wind_rel_u: float, wind_rel_v: float, theta: float, t_ns: int
) -> Any:
    """The anemometer of a robot heading ``theta``: the relative wind (world frame, design
    §3.2) as a speed and the direction it blows towards in the robot's frame."""
    speed = math.hypot(wind_rel_u, wind_rel_v)
    direction = wrap(math.atan2(wind_rel_v, wind_rel_u) - theta) if speed > 0.0 else 0.0
    return ts.anemometer(speed, direction, t_ns, base_link(robot), f"robot{robot}/anemometer")


def wind_rel_of(reading: Any, theta: float) -> tuple[float, float]:
    """The inverse of ``anemometer_reading``: the relative wind in the world frame."""
    a = float(reading.wind_direction) + theta
    s = float(reading.wind_speed)
    return s * math.cos(a), s * math.sin(a)


def robot_tf(robot: int | str, x: float, y: float, theta: float, t_ns: int) -> Any:
    return ts.transform(MAP, base_link(robot), x, y, theta, t_ns)


def arena_markers(arena: dict[str, Any], t_ns: int) -> list[Any]:
    """Walls, source, start and end points of ``arena`` (``arena_of`` in
    ``services/viewer/arena.py``)."""
    x, y = float(arena["x_m"]), float(arena["y_m"])
    sx, sy = arena["source"]
    out = [
        ts.marker(
            "arena",
            0,
            "LINE_STRIP",
            t_ns,
            points=[(0, 0), (x, 0), (x, y), (0, y), (0, 0)],
            rgb="#3c3c3c",
            scale=(0.05, 0.0, 0.0),
        ),
        ts.marker(
            "source", 0, "SPHERE", t_ns, at=(sx, sy, 0.0), rgb="#c0392b", scale=(0.3, 0.3, 0.3)
        ),
    ]
    for n, r in enumerate(arena["robots"]):
        (ax, ay), (bx, by) = r["start"], r["end"]
        out.append(
            ts.marker("start", n, "CUBE", t_ns, at=(ax, ay, 0.0), rgb="#6b6b6b", scale=(0.18,) * 3)
        )
        out.append(
            ts.marker("end", n, "CUBE", t_ns, at=(bx, by, 0.0), rgb="#2ca02c", scale=(0.18,) * 3)
        )
    return out


def trackout_marker(to: dict[str, Any], n_robots: int, t_ns: int) -> Any:
    """A Track-Out (``trackout_json`` in ``services/viewer/scene.py``) as a line, start -> end,
    coloured by its outcome; one id per robot and index, so each stays drawn."""
    (x0, y0), (x1, y1) = to["start"], to["end"]
    return ts.marker(
        "trackouts",
        int(to["index"]) * max(n_robots, 1) + int(to["robot"]),
        "LINE_STRIP",
        t_ns,
        points=[(x0, y0), (x1, y1)],
        rgb=OUTCOME_RGB[to["outcome"]],
        scale=(0.04, 0.0, 0.0),
    )


def vt_marker(vt: dict[str, Any], ident: int, t_ns: int) -> Any:
    """A stored virtual trail (start -> end), as the replay lists them."""
    return ts.marker(
        "vts",
        ident,
        "LINE_STRIP",
        t_ns,
        points=[(vt["sx"], vt["sy"]), (vt["ex"], vt["ey"])],
        rgb="#5a5a5a",
        scale=(0.03, 0.0, 0.0),
        alpha=0.8,
    )


def plume_marker(frame: PlumeFrame, t_ns: int) -> Any:
    """The plume frame as a cube list: one cube per cell with gas, shaded by its level
    (``PlumeFrame.levels``: 0-255 on a log scale)."""
    points, colors = [], []
    levels = frame.levels
    for j in range(frame.ny):
        for i in range(frame.nx):
            level = levels[j * frame.nx + i]
            if level == 0:
                continue
            points.append((frame.x0_m + i * frame.cell_m, frame.y0_m + j * frame.cell_m))
            shade = 255 - round(0.7 * level)
            colors.append(f"#ff{shade:02x}{max(0, shade - 60):02x}")
    return ts.marker(
        "plume",
        0,
        "CUBE_LIST",
        t_ns,
        points=points,
        colors=colors,
        rgb=PLUME_RGB,
        scale=(frame.cell_m, frame.cell_m, 0.01),
        alpha=0.6,
    )
