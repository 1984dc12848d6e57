"""An emulated ROS 2 fleet: our world simulator behind the topics a real fleet offers.

    python -m services.ros2.fleet --field S --seed 3 --robots 4 [--pose-hz 2 --sensor-hz 2]
                                  [--domain 0] [--namespace /cpt] [--dds | --dds-only]

Each robot subscribes to ``robot<i>/cmd_vel`` (``geometry_msgs/msg/Twist``: ``linear.x`` m/s,
``angular.z`` rad/s) and publishes ``robot<i>/pose`` (``PoseStamped`` in ``map``),
``robot<i>/gas`` and ``robot<i>/anemometer`` (``olfaction_msgs``), as a robot driver plus an
overhead tracker would (docs/ros2.md). Behind them runs the world simulator's ``World``
(``services/world_sim/world.py``) for the field and seed: the plume spins up, then the world steps once per cycle (``cycle_s``, 0.5 s)
in real time with each robot's newest command (held from cycle to cycle, zero until the first),
and the publishers send the newest state at their own rates. Poses are the world's ground truth
(what a tracking system measures), gas the simulated sensor's reading, the anemometer the wind
relative to the moving robot, in the robot's frame. Over rmw_zenoh's layout on the deployment's
Zenoh network; with ``--dds`` over DDS as well.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import time
from pathlib import Path
from typing import Any

from protocol.messages import Command, Observation, RunRequest, TruthFrame
from services.ros2 import topics as tp
from services.ros2 import typestore as ts
from services.ros2.lab import Lab, LabRobot, lab_toml
from services.ros2.rmw_zenoh import Node
from services.ros2.zenoh_node import ZenohNode
from services.runtime import (
    ServiceContext,
    add_session_args,
    exit_process,
    run_service,
    settings_from_args,
)
from services.world_sim.world import World

log = logging.getLogger("cpt.ros2.fleet")
V_LIMIT_M_S, OMEGA_LIMIT_RAD_S = 1.0, 50.0  # protocol.messages.Command's bounds


def command_of(run: str, robot: int, k: int, twist: Any | None) -> Command:
    """A Twist as the world's command for cycle ``k`` (zero without one), within its bounds."""
    v = 0.0 if twist is None else float(twist.linear.x)
    w = 0.0 if twist is None else float(twist.angular.z)
    v = max(-V_LIMIT_M_S, min(V_LIMIT_M_S, v))
    w = max(-OMEGA_LIMIT_RAD_S, min(OMEGA_LIMIT_RAD_S, w))
    return Command(run=run, robot=robot, k=k, v_m_s=v, omega_rad_s=w)


class EmulatedFleet:
    """The world of ``request`` behind per-robot ROS 2 topics on ``transports``."""

    def __init__(self, request: RunRequest, transports: list[Any]) -> None:
        self.world = World(request, sim_id="fleet")
        self.run = request.run
        self.transports = transports
        self.twists: dict[int, Any] = {}
        self.observations: dict[int, Observation] = {}
        self.truth: TruthFrame | None = None
        self.robots = list(range(request.n_robots))
        self.pubs: dict[str, list[Any]] = {}
        for r in self.robots:
            for topic in (tp.pose_topic(r), tp.gas_topic(r), tp.anemometer_topic(r)):
                self.pubs[topic.name] = [t.publisher(topic) for t in transports]

    def on_twist(self, robot: int, twist: Any) -> None:
        self.twists[robot] = twist

    def start(self) -> None:
        """Spin the plume up (seconds of CPU) and take cycle 0's state."""
        obs = self.world.reset()
        self.observations = {o.robot: o for o in obs}
        self.truth = self.world.truth

    def step(self) -> None:
        """One cycle with each robot's newest command."""
        k = self.world.k
        commands = {r: command_of(self.run, r, k, self.twists.get(r)) for r in self.world.awaiting}
        obs, truth = self.world.step(commands)
        self.observations = {o.robot: o for o in obs}
        self.truth = truth

    def _publish(self, topic_name: str, message: Any) -> None:
        for p in self.pubs[topic_name]:
            p.publish(message)

    def publish_poses(self) -> None:
        if self.truth is None:
            return
        now = time.time_ns()
        for r in self.truth.robots:
            self._publish(tp.pose_topic(r.robot).name, ts.pose_stamped(r.x, r.y, r.theta, now))

    def publish_sensors(self) -> None:
        if self.truth is None:
            return
        now = time.time_ns()
        theta = {r.robot: r.theta for r in self.truth.robots}
        for robot, o in self.observations.items():
            frame = tp.base_link(robot)
            self._publish(tp.gas_topic(robot).name, ts.gas_sensor(o.gas, now, frame))
            self._publish(
                tp.anemometer_topic(robot).name,
                tp.anemometer_reading(robot, o.wind_rel_u, o.wind_rel_v, theta[robot], now),
            )


def fleet_request(args: argparse.Namespace) -> RunRequest:
    return RunRequest(
        run="fleet", field=args.field, method="bus", n_robots=args.robots, seed=args.seed
    )


def lab_of(world: World, domain: int, namespace: str, sim: str = "lab0") -> Lab:
    """The lab a real fleet like this one would be described by (docs/ros2.md)."""
    st = world.started
    return Lab(
        sim=sim,
        arena=(world.layout.x_m, world.layout.y_m),
        source=(st.source_at.x, st.source_at.y),
        robots=tuple(
            LabRobot(
                id=r.robot,
                start=(r.start.x, r.start.y),
                end=(r.end.x, r.end.y),
                pose=tp.pose_topic(r.robot),
                gas=tp.gas_topic(r.robot),
                anemometer=tp.anemometer_topic(r.robot),
                cmd_vel=tp.cmd_vel_topic(r.robot),
            )
            for r in st.robots
        ),
        cycle_s=st.cycle_s,
        domain=domain,
        namespace=namespace,
    )


async def _every(period_s: float, action: Any) -> None:
    """Call ``action`` at ``t0 + n * period_s`` (no drift)."""
    t0 = time.monotonic()
    n = 0
    while True:
        n += 1
        action()
        await asyncio.sleep(max(0.0, t0 + n * period_s - time.monotonic()))


async def serve(ctx: ServiceContext, args: argparse.Namespace) -> None:
    node = Node(args.domain, args.namespace or f"/{ctx.keys.root}", args.node_name)
    zn = ZenohNode(ctx.bus, node) if not args.dds_only else None
    transports: list[Any] = [zn] if zn is not None else []
    dds = None
    if args.dds or args.dds_only:
        from services.ros2.dds import DdsNode

        dds = DdsNode(node, peers=args.dds_peers.split(","))
        transports.append(dds)
    fleet = EmulatedFleet(fleet_request(args), transports)
    await asyncio.to_thread(fleet.start)
    ctx.ready()
    ctx.log.info("fleet up", extra={"robots": args.robots, "field": args.field})

    async def take_zenoh(robot: int) -> None:
        topic = tp.cmd_vel_topic(robot)
        assert zn is not None
        async with zn.subscribe(topic) as sub:
            async for sample in sub:
                with contextlib.suppress(Exception):  # a foreign payload is skipped
                    fleet.on_twist(robot, zn.decode(topic, sample).message)

    def take_dds(readers: dict[int, Any]) -> None:
        from services.ros2.dds import from_idl

        for robot, reader in readers.items():
            for s in reader.take(N=16):
                fleet.on_twist(robot, from_idl(s, ts.TWIST))

    try:
        async with asyncio.TaskGroup() as tg:
            for r in fleet.robots:
                if zn is not None:
                    tg.create_task(take_zenoh(r))
            if dds is not None:
                readers = {r: dds.reader(tp.cmd_vel_topic(r)) for r in fleet.robots}
                tg.create_task(_every(0.05, lambda: take_dds(readers)))
            tg.create_task(_every(fleet.world.params.cycle_s, fleet.step))
            tg.create_task(_every(1.0 / args.pose_hz, fleet.publish_poses))
            tg.create_task(_every(1.0 / args.sensor_hz, fleet.publish_sensors))
    finally:
        if zn is not None:
            zn.close()
        if dds is not None:
            dds.close()


def cli(argv: list[str] | None = None) -> int:
    from services.ros2.__main__ import add_ros_args

    p = argparse.ArgumentParser(prog="python -m services.ros2.fleet", description=__doc__)
    add_session_args(p)
    add_ros_args(p)
    p.set_defaults(node_name="cpt_fleet")
    p.add_argument("--field", choices=("M", "S", "N"), default="S")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--pose-hz", type=float, default=2.0)
    p.add_argument("--sensor-hz", type=float, default=2.0)
    p.add_argument(
        "--dds-only", action="store_true", help="the topics over DDS only, not over rmw_zenoh"
    )
    p.add_argument(
        "--write-lab",
        type=Path,
        default=None,
        metavar="FILE",
        help="write this fleet's lab TOML (arena, source, robots) for the lab bridge, then exit",
    )
    p.add_argument(
        "--lab-sim",
        default="lab0",
        metavar="NAME",
        help="with --write-lab: the simulator name its lab bridge answers as (one per fleet)",
    )
    args = p.parse_args(argv)
    if args.write_lab is not None:
        world = World(fleet_request(args))
        args.write_lab.write_text(
            lab_toml(lab_of(world, args.domain, args.namespace or "/cpt", args.lab_sim)), "utf-8"
        )
        return 0

    async def entry(ctx: ServiceContext) -> None:
        await serve(ctx, args)

    return run_service(
        "ros2_fleet",
        args.id,
        entry,
        settings_from_args(args),
        shutdown_s=3.0,
        ready="manual",
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
