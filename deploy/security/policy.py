"""Least privilege on the bus: what each role may send, derived from the key contract.

One Zenoh user per role. The router's access control (Zenoh's ``access_control`` section) denies
by default and allows each role, on the messages it *sends to the router* (``ingress``), exactly
the keys its service uses, built by ``protocol.keys`` (never written here by hand). What a
session may *receive* (``egress``) is allowed on the whole root: it is bounded by what it may
subscribe to or query, which the ingress rules decide. Every session runs as a Zenoh client (see
``deploy.deployment``), so all traffic crosses the router and these rules.

Roles and why they hold what they hold:

- ``world``: answers run control (``run/*/start``, ``run/*/abort``, ``sim/*/runs``), publishes a
  run's announce, observations, truth frames and end, subscribes to the robots' commands.
- ``robot``: subscribes to announces, ends and its observations; publishes commands and events;
  is a VT store client (writes, reads, acknowledgements). It cannot answer ``run/*/start`` nor
  publish truth frames.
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
    "robot",
    "store",
    "tracker",
    "operator",
    "observer",
    "viewer",
    "ros2",
    "supervisor",
)
# The role each service of a deployment runs as (deploy/deployment.py).
SERVICE_ROLES = {
    "router": "router",
    "world_sim": "world",
    "robot_agent": "robot",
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


def grants(k: Keys) -> dict[str, list[Grant]]:
    """Role -> what it may send to the router (ingress)."""
    run_channels = (
        k.run_announce("*"),
        k.run_end("*"),
        k.truth("*"),
        k.event("*", "*"),
        k.plume("*"),
    )
    store_reads = (k.vt_stats(), k.vt_dump(), k.vt_near())
    store_client = [
        Grant(PUT, (k.vt_ops(),)),
        Grant(SUB, (k.vt_ack(),)),
        Grant(QUERY, (k.vt_write(), *store_reads)),
    ]
    out: dict[str, list[Grant]] = {
        "router": [Grant(EVERY_MESSAGE, (f"{k.base}/**", *ros2_keys(k), ROS2_LIVELINESS))],
        "world": [
            Grant(
                ANSWER,
                (k.run_start("*"), k.sim_run_start("*", "*"), k.run_abort("*"), k.runs_active("*")),
            ),
            Grant(
                PUT,
                (
                    k.run_announce("*"),
                    k.run_end("*"),
                    k.truth("*"),
                    k.obs("*", "*"),
                    k.fleet_obs("*"),
                    k.plume("*"),
                ),
            ),
            Grant(SUB, (k.cmd("*", "*"), k.host_cmd("*", "*"))),
            Grant(TOKEN, (k.alive_all("world_sim"),)),
        ],
        "robot": [
            Grant(SUB, (k.run_announce("*"), k.run_end("*"), k.obs("*", "*"), k.fleet_obs("*"))),
            Grant(PUT, (k.cmd("*", "*"), k.host_cmd("*", "*"), k.event("*", "*"))),
            Grant(QUERY, (k.runs_active("*"),)),
            *store_client,
            Grant(TOKEN, (k.alive_all("robot_agent"), k.alive_all("robot"))),
        ],
        "store": [
            Grant(ANSWER, (k.vt_write(), k.vt_sync(), *store_reads)),
            Grant(SUB, (k.vt_ops(), k.vt_digest())),
            Grant(PUT, (k.vt_ack(), k.vt_digest())),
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
        "supervisor": [Grant(TOKEN, (k.alive_all("deploy"),))],
    }
    for role in ROLES:
        out[role].append(Grant(LIVELINESS_READ, (k.alive_all(),)))
    return out


ROS2_LIVELINESS = "@ros2_lv/**"


def ros2_keys(k: Keys) -> tuple[str, ...]:
    """The gateway's ROS 2 topics on every domain: its namespace ``/<root>`` and ``/tf``."""
    return (f"*/{k.root}/**", "*/tf/**")


def access_control(k: Keys) -> dict[str, Any]:
    """Zenoh's ``access_control`` section (zenoh 1.x: rules, subjects, policies; deny by default)."""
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
    for role, role_grants in grants(k).items():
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
        subjects.append({"id": role, "usernames": [role]})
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
