"""``python -m services.robot_agent --robots 0-3 [--connect tcp/127.0.0.1:7447] ...``

Hosts the given robots in one process (see ``services.robot_agent.service``). Session flags are
the runtime's (``--connect``, ``--listen``, ``--mode``, ``--root``, ``--id``, TLS and auth).
"""

from __future__ import annotations

import argparse
import functools

from services.robot_agent.service import main, parse_robots
from services.runtime import add_session_args, exit_process, run_service, settings_from_args


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m services.robot_agent",
        description="Robot agents (design §3): answer every observation of the hosted robots.",
    )
    p.add_argument(
        "--robots",
        default="0-3",
        help="robot ids to host: a range or list, e.g. 0-3 or 0,2,5-7 (default 0-3)",
    )
    p.add_argument(
        "--sim-grace-s",
        type=float,
        default=0.0,
        help="leave a simulator's runs only if its token is not back within this (fail-over)",
    )
    p.add_argument(
        "--messages",
        choices=("auto", "batch", "robot"),
        default="auto",
        help="one observation batch in and one command batch out per cycle (batch), or one "
        "message each way per robot (robot); auto: batch when hosting two robots or more",
    )
    add_session_args(p)
    args = p.parse_args(argv)
    try:
        robots = parse_robots(args.robots)
    except ValueError as exc:
        p.error(str(exc))
    return run_service(
        "robot_agent",
        args.id,
        functools.partial(
            main, robots=robots, sim_grace_s=args.sim_grace_s, messages=args.messages
        ),
        settings_from_args(args),
        shutdown_s=5.0,
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
