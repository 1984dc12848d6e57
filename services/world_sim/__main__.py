"""``python -m services.world_sim [--connect tcp/127.0.0.1:7447] [--id sim0] ...``

The world simulator service (``services.world_sim.service``). Session flags are the runtime's
(``--connect``, ``--listen``, ``--mode``, ``--root``, ``--id``, TLS and auth); ``--id`` is the
simulator's name in ``RunStarted.sim`` and its token ``alive/world_sim/<id>``.
"""

from __future__ import annotations

import argparse
import functools

from services.runtime import add_session_args, exit_process, run_service, settings_from_args
from services.world_sim.service import SimSettings, main


def parse_fleet_flags(values: list[str] | None) -> dict[str, frozenset[int]] | None:
    """``--fleet HOST=ROBOTS`` flags -> host -> robots (None without any)."""
    if not values:
        return None
    from services.robot_agent.service import parse_robots

    out: dict[str, frozenset[int]] = {}
    for v in values:
        host, sep, robots = v.partition("=")
        if not sep or not host:
            raise ValueError(f"--fleet expects HOST=ROBOTS, got {v!r}")
        out[host] = frozenset(parse_robots(robots))
    return out


def cli(argv: list[str] | None = None) -> int:
    d = SimSettings()
    p = argparse.ArgumentParser(
        prog="python -m services.world_sim",
        description="World simulator (design §4): runs named runs, lock-step or real time.",
    )
    p.add_argument(
        "--join-timeout-s",
        type=float,
        default=d.join_timeout_s,
        help="wait this long for a run's robot tokens, then drop the missing ones",
    )
    p.add_argument(
        "--subscriber-timeout-s",
        type=float,
        default=d.subscriber_timeout_s,
        help="wait this long for each robot's observation subscriber after announcing",
    )
    p.add_argument(
        "--resend-s",
        type=float,
        default=d.resend_s,
        help="lock-step: re-send an observation whose command is missing this long",
    )
    p.add_argument(
        "--cycle-timeout-s",
        type=float,
        default=d.cycle_timeout_s,
        help="lock-step: drop a robot whose command is missing this long",
    )
    p.add_argument(
        "--drop-grace-s",
        type=float,
        default=d.drop_grace_s,
        help="drop a robot whose token vanished only if it is not back within this (fail-over)",
    )
    p.add_argument("--max-runs", type=int, default=d.max_runs, help="runs at once (default 64)")
    p.add_argument(
        "--plume-every",
        type=int,
        default=d.plume_every,
        help="cycles between plume frames for watchers (0: none)",
    )
    p.add_argument(
        "--fleet",
        action="append",
        default=None,
        metavar="HOST=ROBOTS",
        help="a robot-agent process and its robots, e.g. robots0-1=0,1 (repeatable; secured "
        "deployments): a host's command batch may carry only its own robots' commands",
    )
    add_session_args(p)
    args = p.parse_args(argv)
    try:
        fleet = parse_fleet_flags(args.fleet)
    except ValueError as exc:
        p.error(str(exc))
    settings = SimSettings(
        join_timeout_s=args.join_timeout_s,
        subscriber_timeout_s=args.subscriber_timeout_s,
        resend_s=args.resend_s,
        cycle_timeout_s=args.cycle_timeout_s,
        max_runs=args.max_runs,
        drop_grace_s=args.drop_grace_s,
        plume_every=args.plume_every,
        fleet=fleet,
    )
    return run_service(
        "world_sim",
        args.id,
        functools.partial(main, settings=settings),
        settings_from_args(args),
        shutdown_s=5.0,
        log_level=args.log_level,
        ready="manual",  # the token once the queryables are declared (service.Simulator.serve)
    )


if __name__ == "__main__":
    exit_process(cli())
