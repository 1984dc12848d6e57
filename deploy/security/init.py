"""``cpt security init DIR``: everything a secured deployment needs, in one directory.

    cpt security init secure/                       # one machine, router on tls/127.0.0.1:7447
    cpt security init secure/ --host A=10.0.0.5 --host B=10.0.0.6 --router tls/10.0.0.5:7447
    cpt up -f secure/deployment.toml                # prints `ready` like the plain one
    cpt status --security secure/                   # observer credentials (read-only)

Writes (private keys and passwords mode 0600)::

    DIR/certs/ca.pem, ca.key          the deployment's own certificate authority
    DIR/certs/<host>.pem, <host>.key  one certificate per host (names and addresses as SANs)
    DIR/certs/agent-<id>.pem, .key    one certificate per robot-agent process (its user as CN)
    DIR/secrets/<role>.password       one user per role (deploy.security.policy.ROLES) and one
                                      per robot-agent process, agent-<id> (--agent, --agents)
    DIR/secrets/users.txt             the router's user:password dictionary
    DIR/acl.json                      least-privilege access control derived from the key contract
    DIR/security.toml                 what `--security DIR` reads (router, CA, hosts, roles)
    DIR/deployment.toml               the default deployment, secured: TLS with mutual
                                      authentication, a user per service, access control

Keep ``ca.key`` offline once the host certificates exist; copy to each machine the directory
without it (and with only that machine's host key, if you like).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import secrets
import sys
from pathlib import Path

from deploy.deployment import (
    DEFAULT_FILE,
    ROUTER,
    Deployment,
    DeploymentError,
    load,
    robots_instance_id,
)
from deploy.security.certs import HostSpec, make_ca, make_host
from deploy.security.policy import (
    AGENT_ROLE,
    ROLES,
    Fleet,
    access_control,
    agent_user,
    check_fleet,
)
from protocol.keys import DEFAULT_ROOT, Keys, check_id
from services.robot_agent.service import parse_robots

DEFAULT_SECURE_ROUTER = "tls/127.0.0.1:7447"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "security",
        help="create the certificates, users and access control of a secured deployment",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="security_command", metavar="COMMAND", required=True)
    i = sub.add_parser("init", help="write DIR (see cpt security --help)")
    i.add_argument("dir", type=Path, metavar="DIR")
    i.add_argument(
        "--host",
        action="append",
        default=None,
        metavar="NAME[=ADDR,...]",
        help="a machine and the addresses it is reached at (repeatable; default localhost)",
    )
    i.add_argument(
        "--router",
        default=DEFAULT_SECURE_ROUTER,
        help=f"the router endpoint (default {DEFAULT_SECURE_ROUTER})",
    )
    i.add_argument("--root", default=DEFAULT_ROOT, help="key root (default cpt)")
    i.add_argument(
        "--deployment", "-f", type=Path, default=None, help="services to secure (default local)"
    )
    i.add_argument(
        "--agent",
        action="append",
        default=None,
        metavar="[ID=]ROBOTS",
        help="a robot-agent process and the robots it hosts, e.g. 0-1 (id robots0-1) or "
        "b=2,3 (repeatable; default the deployment's own agents)",
    )
    i.add_argument(
        "--agents",
        type=int,
        default=None,
        metavar="M",
        help="spread --robots robots over M robot-agent processes instead",
    )
    i.add_argument(
        "--robots", type=int, default=4, metavar="N", help="robots that --agents spreads (4)"
    )
    i.add_argument("--force", action="store_true", help="overwrite an existing DIR")
    i.set_defaults(func=run)


def parse_hosts(values: list[str] | None) -> list[HostSpec]:
    out = []
    for v in values or ["localhost"]:
        name, _, addrs = v.partition("=")
        check_id(name, "host name")
        out.append(HostSpec(name, tuple(a.strip() for a in addrs.split(",") if a.strip())))
    if len({h.name for h in out}) != len(out):
        raise DeploymentError("--host: every host needs its own name")
    return out


def parse_fleet(agents: list[str] | None, count: int | None, robots: int) -> Fleet | None:
    """The fleet layout of ``--agent`` (``[ID=]ROBOTS``) or ``--agents M --robots N`` (robots
    spread in contiguous blocks, as even as can be); None: the deployment's own."""
    if agents and count is not None:
        raise DeploymentError("give --agent or --agents, not both")
    fleet: Fleet = {}
    if count is not None:
        if not 1 <= count <= robots:
            raise DeploymentError(f"--agents {count}: between 1 and --robots ({robots})")
        for a in range(count):
            ids = tuple(range(a * robots // count, (a + 1) * robots // count))
            fleet[robots_instance_id(f"{ids[0]}-{ids[-1]}")] = ids
        return fleet
    if not agents:
        return None
    for item in agents:
        name, sep, spec = item.rpartition("=")
        try:
            ids = tuple(parse_robots(spec))
        except ValueError as exc:
            raise DeploymentError(f"--agent {item!r}: {exc}") from None
        agent = check_id(name if sep else robots_instance_id(spec), "agent id")
        if agent in fleet:
            raise DeploymentError(f"--agent: {agent!r} given twice")
        fleet[agent] = ids
    try:
        check_fleet(fleet)
    except ValueError as exc:
        raise DeploymentError(f"--agent: {exc}") from None
    return fleet


def fleet_of(base: Deployment) -> Fleet:
    """The robot-agent processes of a deployment file and the robots each hosts (--robots)."""
    spec = base.services.get("robot_agent")
    if spec is None:
        return {}
    out: Fleet = {}
    for agent in spec.instance_ids():
        args = [*spec.args, *spec.instance_args.get(agent, [])]
        given = [b for a, b in itertools.pairwise(args) if a == "--robots"]
        if not given:
            raise DeploymentError(f"robot_agent {agent!r} has no --robots: give --agent")
        out[agent] = tuple(parse_robots(given[-1].replace("{id}", agent)))  # the last one wins
    check_fleet(out)
    return out


def _secret_file(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))  # a TOML basic string is a JSON string


def deployment_toml(
    base: Deployment, router: str, root: str, host: str, fleet: Fleet | None = None
) -> str:
    """The services of ``base``, on a TLS router, each authenticating as its role; with a
    ``fleet``, the robot agents are its processes (each its own user and certificate)."""
    lines = [
        "# A secured deployment written by `cpt security init`: TLS with mutual authentication,",
        "# one user per role, least-privilege access control on the router. Every service runs",
        "# as a Zenoh client, so all traffic crosses the router and its access control.",
        "#   cpt up -f <this file>                   start it (prints `ready`)",
        "#   cpt status --security <this directory>  look at it (observer: read-only)",
        "",
        "[deployment]",
        f"root = {_toml_value(root)}",
        f"router = {_toml_value(router)}",
        'mode = "client"',
        "",
        "[security]                      # paths relative to this file",
        'tls_ca = "certs/ca.pem"',
        f"tls_cert = {_toml_value(f'certs/{host}.pem')}   # this machine's (cpt up --host NAME)",
        f"tls_key = {_toml_value(f'certs/{host}.key')}",
        "mtls = true",
        'credentials = "secrets"         # <role>.password: each service authenticates as its role',
        'auth_dictionary = "secrets/users.txt"   # router only',
        'access_control = "acl.json"             # router only',
    ]
    for name, spec in base.services.items():
        lines += ["", f"[services.{name}]", f"module = {_toml_value(spec.module)}"]
        if name == "robot_agent" and fleet is not None:
            args = _without_robots(spec.args)
            lines.append(f"ids = {_toml_value(list(fleet))}")
            if args:
                lines.append(f"args = {_toml_value(args)}")
            for agent, robots in fleet.items():
                spec_text = ",".join(str(r) for r in robots)
                lines.append(f"instance_args.{agent} = {_toml_value(['--robots', spec_text])}")
            lines.append(f"role = {_toml_value(AGENT_ROLE)}   # agent-<id>: its own user and cert")
            continue
        if spec.ids is not None:
            lines.append(f"ids = {_toml_value(spec.ids)}")
        elif spec.count is not None:
            lines += [f"count = {spec.count}", f"id_prefix = {_toml_value(spec.id_prefix)}"]
        args = list(spec.args)
        if name == "world_sim" and fleet:
            # the world checks that a host's command batch carries only its own robots
            for agent, robots in fleet.items():
                args += ["--fleet", f"{agent}={','.join(str(r) for r in robots)}"]
        if args:
            lines.append(f"args = {_toml_value(args)}")
        for k, v in spec.instance_args.items():
            lines.append(f"instance_args.{k} = {_toml_value(v)}")
        if spec.role:
            lines.append(f"role = {_toml_value(spec.role)}")
    return "\n".join(lines) + "\n"


def _without_robots(args: list[str]) -> list[str]:
    out, skip = [], False
    for a in args:
        if skip:
            skip = False
        elif a == "--robots":
            skip = True
        else:
            out.append(a)
    return out


def init(
    out: Path,
    hosts: list[HostSpec],
    *,
    router: str = DEFAULT_SECURE_ROUTER,
    root: str = DEFAULT_ROOT,
    deployment: Path | None = None,
    fleet: Fleet | None = None,
) -> Fleet:
    """Write the whole directory (see the module's docstring); returns the fleet layout."""
    base = load(deployment or DEFAULT_FILE)
    if ROUTER not in base.services:
        raise DeploymentError("the deployment to secure has no router service")
    layout = fleet if fleet is not None else fleet_of(base)
    certs, secrets_dir = out / "certs", out / "secrets"
    ca, ca_key = make_ca(certs)
    host_files = {h.name: make_host(certs, h, ca, ca_key) for h in hosts}
    users = [*ROLES, *(agent_user(a) for a in layout)]
    for agent in layout:  # a client certificate per agent process, its user as the CN
        make_host(certs, HostSpec(agent_user(agent)), ca, ca_key)
    secrets_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    passwords = {role: secrets.token_urlsafe(24) for role in users}
    for role, pw in passwords.items():
        _secret_file(secrets_dir / f"{role}.password", pw + "\n")
    _secret_file(secrets_dir / "users.txt", "".join(f"{r}:{p}\n" for r, p in passwords.items()))
    (out / "acl.json").write_text(json.dumps(access_control(Keys(root), layout), indent=1) + "\n")
    index = [
        "# Read by `--security DIR` (services.runtime.credentials).",
        f"router = {_toml_value(router)}",
        f"root = {_toml_value(root)}",
        'ca = "certs/ca.pem"',
        'credentials = "secrets"',
    ]
    for name, (pem, key) in host_files.items():
        index += ["", f"[hosts.{name}]", f'cert = "certs/{pem.name}"', f'key = "certs/{key.name}"']
    (out / "security.toml").write_text("\n".join(index) + "\n")
    (out / "deployment.toml").write_text(deployment_toml(base, router, root, hosts[0].name, layout))
    load(out / "deployment.toml")  # what we wrote must load
    return layout


def run(args: argparse.Namespace) -> int:
    out: Path = args.dir
    if (out / "security.toml").exists() and not args.force:
        print(
            f"cpt security init: {out} already holds a deployment's secrets (--force)",
            file=sys.stderr,
        )
        return 2
    try:
        hosts = parse_hosts(args.host)
        out.mkdir(parents=True, exist_ok=True)
        fleet = parse_fleet(args.agent, args.agents, args.robots)
        layout = init(
            out, hosts, router=args.router, root=args.root, deployment=args.deployment, fleet=fleet
        )
    except (DeploymentError, ValueError) as exc:
        print(f"cpt security init: {exc}", file=sys.stderr)
        return 2
    agents = ", ".join(f"{agent_user(a)} (robots {list(r)})" for a, r in layout.items())
    print(f"wrote {out}: CA and certificates for {', '.join(h.name for h in hosts)}, "
          f"users {', '.join(ROLES)}, {agents}, acl.json, deployment.toml")  # fmt: skip
    print(f"start it with: cpt up -f {out / 'deployment.toml'}")
    return 0
