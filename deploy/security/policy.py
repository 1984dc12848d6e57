"""Least privilege on the bus: what each role may send, derived from the key contract.

One Zenoh user per role. The router's access control (Zenoh's ``access_control`` section) denies
by default and allows each role, on the messages it *sends to the router* (``ingress``), exactly
the keys its service uses, built by ``protocol.keys`` (never written here by hand). What a
session may *receive* (``egress``) is allowed on the whole root: it is bounded by what it may
subscribe to or query, which the ingress rules decide. Every session runs as a Zenoh client (see
``deploy.deployment``), so all traffic crosses the router and these rules.

Roles and why they hold what they hold:

- ``world``: answers run control (``run/*/start``, ``run/*/abort``, ``sim/*/runs|briefs``),
  publishes a run's announce and brief, observations, truth frames and end, subscribes to the
  robots' commands.
- ``agent-<id>``, one user (and one certificate, whose common name is the user) per robot-agent
  process ``<id>`` of the fleet layout (``Fleet``): subscribes to briefs (a run's announce without
  the source: no robot is told where it is, and the announce itself is closed to agents), ends,
  the fleet's observations and its own robots'; publishes commands and events of **its own robots only**
  (``run/*/robot/<i>/cmd|event``) and its own batch (``run/*/host/<id>/cmd``); declares only its
  own liveliness tokens (``alive/robot_agent/<id>``, ``alive/robot/<i>``); is a VT store client.
  It cannot answer ``run/*/start``, publish truth frames, or speak for another agent's robots.
  What a static ACL cannot scope: the VT store keys of the runs an agent takes part in (runs and
  their databases are named at run time, the router's ACL is fixed at start), so every agent may
  write any database; the store's admission bounds (services/vt_store/admission.py) and the
  threat model in docs/deploy.md say what that still allows.
- ``store``: a VT store replica (its queryables, the operation log and digests, anti-entropy).
- ``tracker``: subscribes to every run's channels, answers ``tracker/**``, publishes its notices.
- ``operator``: starts and aborts runs and reads results (``cpt run``, ``campaign``, ...).
- ``observer``: reads (``cpt status``, ``cpt store stats|ls|dump|near``, tracker queries, run
  channels); cannot start runs nor change the store.
- ``viewer``: the web viewer service: what an observer reads, plus the plume frames, the active
  runs and its own token.
- ``ros2``: the ROS 2 gateway (docs/ros2.md): reads the run channels, observations and commands,
  publishes the ROS 2 topics (``<domain>/<root>/**`` and ``<domain>/tf/**``) and declares
  rmw_zenoh's liveliness tokens (``@ros2_lv/**``). Every session may receive those topics.
- ``lab``: the lab bridge (docs/ros2.md), which stands in for the world simulator when the robots
  are real: what ``world`` holds for run control and a run's channels (not the plume frames), plus
  the robots' ROS 2 topics both ways (their poses and readings in, ``cmd_vel`` out) and rmw_zenoh's
  liveliness tokens.
- ``robots``: a fleet's ROS 2 drivers and trackers on the Zenoh network (rmw_zenoh), or the
  emulated fleet (``services.ros2.fleet``): the ROS 2 topics and tokens only, nothing of the
  runs, the store or the tracker.
- ``supervisor``: ``cpt up`` itself (liveliness only, and its own token).
- ``router``: other routers (a router-to-router link carries everything).

Everyone may read liveliness (who is alive); a token may only be declared under one's own
services' names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol.keys import Keys

ROLES = (
    "router",
    "world",
    "store",
    "tracker",
    "operator",
    "observer",
    "viewer",
    "ros2",
    "lab",
    "robots",
    "supervisor",
)
AGENT_ROLE = "agent-{id}"  # a robot-agent process's user: one per process of the fleet layout
# The role each service of a deployment runs as (deploy/deployment.py); "{id}": the instance id.
SERVICE_ROLES = {
    "router": "router",
    "world_sim": "world",
    "robot_agent": AGENT_ROLE,
    "vt_store": "store",
    "tracker": "tracker",
    "viewer": "viewer",
    "ros2_gateway": "ros2",
}

PUT = ("put", "delete")
SUB = ("declare_subscriber",)
QUERY = ("query",)
ANSWER = ("declare_queryable", "reply")
TOKEN = ("liveliness_token",)
LIVELINESS_READ = ("liveliness_query", "declare_liveliness_subscriber")
EVERY_MESSAGE = PUT + SUB + QUERY + ANSWER + TOKEN + LIVELINESS_READ


@dataclass(frozen=True)
class Grant:
    messages: tuple[str, ...]
    keys: tuple[str, ...]


Fleet = dict[str, tuple[int, ...]]  # robot-agent process id -> the robots it hosts
DEFAULT_FLEET: Fleet = {"robots0-3": (0, 1, 2, 3)}  # deploy/deployments/local.toml's one agent


def agent_user(agent: str) -> str:
    return AGENT_ROLE.replace("{id}", agent)


def check_fleet(fleet: Fleet) -> None:
    """Every robot hosted by one agent only, every agent hosting at least one."""
    seen: dict[int, str] = {}
    for agent, robots in fleet.items():
        if not robots:
            raise ValueError(f"agent {agent!r} hosts no robot")
        for r in robots:
            if r in seen:
                raise ValueError(f"robot {r} is hosted by both {seen[r]!r} and {agent!r}")
            seen[r] = agent


def agent_grants(k: Keys, agent: str, robots: tuple[int, ...]) -> list[Grant]:
    """What one robot-agent process may send: its own robots' keys, the shared reads."""
    return [
        Grant(
            SUB,
            (
                k.run_brief("*"),  # not the announce: a robot is not told where the source is
                k.run_end("*"),
                k.fleet_obs("*"),
                *(k.obs("*", r) for r in robots),
            ),
        ),
        Grant(
            PUT,
            (
                *(k.cmd("*", r) for r in robots),
                *(k.event("*", r) for r in robots),
                k.host_cmd("*", agent),
            ),
        ),
        Grant(QUERY, (k.runs_brief("*"),)),
        *store_client_grants(k),
        Grant(
            TOKEN,
            (k.alive("robot_agent", agent), *(k.alive("robot", r) for r in robots)),
        ),
    ]


def store_client_grants(k: Keys) -> list[Grant]:
    store_reads = (k.vt_stats(), k.vt_dump(), k.vt_near())
    return [
        Grant(PUT, (k.vt_ops(), k.vt_batch())),
        Grant(SUB, (k.vt_ack(), k.vt_acks())),
        Grant(QUERY, (k.vt_write(), *store_reads)),
    ]


def grants(k: Keys, fleet: Fleet | None = None) -> dict[str, list[Grant]]:
    """Role -> what it may send to the router (ingress); one ``agent-<id>`` role per agent."""
    fleet = DEFAULT_FLEET if fleet is None else fleet
    check_fleet(fleet)
    run_channels = (
        k.run_announce("*"),
        k.run_end("*"),
        k.truth("*"),
        k.event("*", "*"),
        k.plume("*"),
    )
    store_reads = (k.vt_stats(), k.vt_dump(), k.vt_near())
    # What a simulator (the world, or the lab bridge standing in for it) answers, publishes and
    # takes: run control, a run's channels, the robots' commands.
    sim_answers = (
        k.run_start("*"),
        k.sim_run_start("*", "*"),
        k.runs_active("*"),
        k.runs_brief("*"),
    )
    sim_puts = (
        k.run_announce("*"),
        k.run_brief("*"),
        k.run_end("*"),
        k.truth("*"),
        k.obs("*", "*"),
        k.fleet_obs("*"),
    )
    sim_subs = (k.cmd("*", "*"), k.host_cmd("*", "*"))
    out: dict[str, list[Grant]] = {
        "router": [Grant(EVERY_MESSAGE, (f"{k.base}/**", *ros2_keys(k), ROS2_LIVELINESS))],
        "world": [
            Grant(ANSWER, (*sim_answers, k.run_abort("*"))),
            Grant(PUT, (*sim_puts, k.plume("*"))),
            Grant(SUB, sim_subs),
            Grant(TOKEN, (k.alive_all("world_sim"),)),
        ],
        "store": [
            Grant(ANSWER, (k.vt_write(), k.vt_sync(), *store_reads)),
            Grant(SUB, (k.vt_ops(), k.vt_batch(), k.vt_digest())),
            Grant(PUT, (k.vt_ack(), k.vt_acks(), k.vt_digest())),
            Grant(QUERY, (k.vt_sync(), k.vt_stats())),
            Grant(TOKEN, (k.alive_all("vt_store"),)),
        ],
        "tracker": [
            Grant(SUB, run_channels),
            Grant(ANSWER, (k.tracker_queries(),)),
            Grant(PUT, (k.tracker_ended(),)),
            Grant(QUERY, (k.runs_active("*"),)),
            Grant(TOKEN, (k.alive_all("tracker"),)),
        ],
        "operator": [
            Grant(
                QUERY,
                (
                    k.run_start("*"),
                    k.sim_run_start("*", "*"),
                    k.run_abort("*"),
                    k.tracker_queries(),
                    *store_reads,
                ),
            ),
            Grant(SUB, (k.tracker_ended(), *run_channels)),
        ],
        "observer": [
            Grant(QUERY, (k.tracker_queries(), *store_reads)),
            Grant(SUB, run_channels),
        ],
        "viewer": [
            Grant(QUERY, (k.tracker_queries(), k.runs_active("*"), *store_reads)),
            Grant(SUB, run_channels),
            Grant(TOKEN, (k.alive_all("viewer"),)),
        ],
        "ros2": [
            Grant(
                SUB,
                (
                    *run_channels,
                    k.obs("*", "*"),
                    k.fleet_obs("*"),
                    k.cmd("*", "*"),
                    k.host_cmd("*", "*"),
                ),
            ),
            Grant(PUT, ros2_keys(k)),
            Grant(TOKEN, (k.alive_all("ros2_gateway"), ROS2_LIVELINESS)),
        ],
        "lab": [
            Grant(ANSWER, sim_answers),
            Grant(PUT, (*sim_puts, *ros2_keys(k))),
            Grant(SUB, (*sim_subs, *ros2_keys(k))),
            Grant(TOKEN, (k.alive_all("world_sim"), ROS2_LIVELINESS)),
        ],
        "robots": [
            Grant(PUT, ros2_keys(k)),
            Grant(SUB, ros2_keys(k)),
            Grant(TOKEN, (k.alive_all("ros2_fleet"), ROS2_LIVELINESS)),
        ],
        "supervisor": [Grant(TOKEN, (k.alive_all("deploy"),))],
    }
    for agent, robots in fleet.items():
        out[agent_user(agent)] = agent_grants(k, agent, robots)
    for role_grants in out.values():
        role_grants.append(Grant(LIVELINESS_READ, (k.alive_all(),)))
    return out


ROS2_LIVELINESS = "@ros2_lv/**"


def ros2_keys(k: Keys) -> tuple[str, ...]:
    """The gateway's ROS 2 topics on every domain: its namespace ``/<root>`` and ``/tf``."""
    return (f"*/{k.root}/**", "*/tf/**")


def access_control(k: Keys, fleet: Fleet | None = None) -> dict[str, Any]:
    """Zenoh's ``access_control`` section (zenoh 1.x: rules, subjects, policies; deny by default).

    An agent's subject is its user *and* its certificate's common name (Zenoh matches a subject
    when every property given matches): its password alone, or another agent's certificate with
    it, opens a session that gets none of its rights."""
    fleet = DEFAULT_FLEET if fleet is None else fleet
    agents = {agent_user(a) for a in fleet}
    rules: list[dict[str, Any]] = [
        {
            "id": "receive",
            "permission": "allow",
            "flows": ["egress"],
            "messages": list(EVERY_MESSAGE),
            "key_exprs": [f"{k.base}/**", *ros2_keys(k), ROS2_LIVELINESS],
        }
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for role, role_grants in grants(k, fleet).items():
        ids = []
        for i, g in enumerate(role_grants):
            rid = f"{role}-{i}"
            ids.append(rid)
            rules.append(
                {
                    "id": rid,
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": list(g.messages),
                    "key_exprs": list(g.keys),
                }
            )
        subject: dict[str, Any] = {"id": role, "usernames": [role]}
        if role in agents:
            subject["cert_common_names"] = [role]
        subjects.append(subject)
        policies.append({"id": role, "rules": ["receive", *ids], "subjects": [role]})
    acl = {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
    check_access_control(acl)
    return acl


def check_access_control(acl: dict[str, Any]) -> None:
    """Raise ``ValueError`` unless the section's ids are unique and every policy names some rules
    and subjects, all of them defined in the section. Zenoh checks the section's shape when it is
    put in a config (``services.runtime.bus.zenoh_config``) but these only when a router opens
    with it, and then refuses to start: this finds them where the section is made."""
    problems: list[str] = []
    defined: dict[str, set[str]] = {}
    for section in ("rules", "subjects", "policies"):
        ids = [item.get("id") for item in acl.get(section, [])]
        problems += [f"{section}: id {i!r} twice" for i in dict.fromkeys(ids) if ids.count(i) > 1]
        defined[section] = {str(i) for i in ids}
    for policy in acl.get("policies", []):
        for section in ("rules", "subjects"):
            named = policy.get(section) or []
            if not named:
                problems.append(f"policy {policy.get('id')!r} names no {section}")
            problems += [
                f"policy {policy.get('id')!r}: no {section[:-1]} {n!r}"
                for n in named
                if n not in defined[section]
            ]
    if problems:
        raise ValueError("access control: " + "; ".join(problems))
