"""``python -m services.ros2``: the ROS 2 gateway service (services/ros2/gateway.py, docs/ros2.md).

Over rmw_zenoh's layout on the deployment's own Zenoh network always; over DDS (Cyclone DDS)
as well with ``--dds``.
"""

from __future__ import annotations

import argparse
import os

from services.ros2.gateway import Gateway, Transport
from services.ros2.rmw_zenoh import Node
from services.ros2.zenoh_node import ZenohNode
from services.runtime import (
    ServiceContext,
    add_session_args,
    exit_process,
    run_service,
    settings_from_args,
)


def add_ros_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("ROS 2")
    g.add_argument(
        "--domain",
        type=int,
        default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
        help="ROS 2 domain id (default $ROS_DOMAIN_ID or 0)",
    )
    g.add_argument(
        "--namespace", default=None, help="the node's namespace (default /<root>, e.g. /cpt)"
    )
    g.add_argument("--node-name", default="cpt_gateway")
    g.add_argument(
        "--dds",
        action="store_true",
        help="also publish over DDS (Cyclone DDS) on rt/<topic> (docs/ros2.md)",
    )
    g.add_argument(
        "--dds-peers",
        default="127.0.0.1",
        help="DDS: the addresses to discover peers at, comma separated (default loopback only)",
    )


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.ros2", description=__doc__)
    add_session_args(p)
    add_ros_args(p)
    p.add_argument(
        "--robots", type=int, default=4, help="publishers declared at start for robots 0..N-1"
    )
    p.add_argument(
        "--lab",
        action="store_true",
        help="real robots (or the emulated fleet) own their pose, gas, anemometer and cmd_vel "
        "topics: publish only /tf, markers and behaviour",
    )
    args = p.parse_args(argv)

    async def entry(ctx: ServiceContext) -> None:
        namespace = args.namespace or f"/{ctx.keys.root}"
        node = Node(args.domain, namespace, args.node_name)
        zn = ZenohNode(ctx.bus, node)
        transports: list[Transport] = [zn]
        dds = None
        if args.dds:
            from services.ros2.dds import DdsNode

            dds = DdsNode(node, peers=args.dds_peers.split(","))
            transports.append(dds)
        gw = Gateway(ctx.bus, ctx.keys, transports, robots=args.robots, robots_own=not args.lab)
        ctx.log.info(
            "ROS 2 gateway up",
            extra={"node": zn.token_key, "domain": args.domain, "dds": bool(args.dds)},
        )
        try:
            await gw.run()
        finally:
            zn.close()
            if dds is not None:
                dds.close()

    return run_service(
        "ros2_gateway",
        args.id,
        entry,
        settings_from_args(args),
        shutdown_s=3.0,
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
