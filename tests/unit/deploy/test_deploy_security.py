"""``cpt security init``: what it writes, and the policy it derives (no processes started; the
lab test tests/integration/lab/test_lab_security.py checks what a router really refuses)."""

from __future__ import annotations

import copy
import ipaddress
import json
import re
import stat
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from deploy.deployment import DeploymentError, load
from deploy.security.init import init, parse_fleet, parse_hosts
from deploy.security.policy import (
    ANSWER,
    PUT,
    ROLES,
    ROS2_LIVELINESS,
    Fleet,
    access_control,
    check_access_control,
    grants,
    ros2_keys,
)
from protocol.keys import Keys
from services.runtime import SessionSettings
from services.runtime.bus import zenoh_config
from services.runtime.credentials import SecurityDirError, session_fields


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("secure")
    init(out, parse_hosts(["A=10.47.0.1", "B=10.47.0.2"]), router="tls/10.47.0.1:7447")
    return out


def _may(role: str, messages: tuple[str, ...], key: str) -> bool:
    return any(set(g.messages) & set(messages) and key in g.keys for g in grants(Keys())[role])


AGENT = "agent-robots0-3"  # the default deployment's one robot-agent process


def test_roles_keep_to_their_keys() -> None:
    k = Keys()
    assert _may("world", ANSWER, k.run_start("*"))
    assert not _may(AGENT, ANSWER, k.run_start("*"))  # a robot cannot answer run start
    assert _may("world", PUT, k.truth("*"))
    assert not _may(AGENT, PUT, k.truth("*"))  # nor publish truth frames
    for key in (k.vt_write(), k.vt_ops()):
        assert not any(_may("observer", m, key) for m in ("put", "query"))
    assert not _may("observer", ("query",), k.run_start("*"))
    assert _may("operator", ("query",), k.run_start("*"))
    acl = access_control(k)
    assert acl["default_permission"] == "deny"
    assert {s["id"] for s in acl["subjects"]} == {*ROLES, AGENT}
    ros2 = {*ros2_keys(k), ROS2_LIVELINESS}  # the ROS 2 gateway's topics and tokens
    for rule in acl["rules"]:
        assert all(e.startswith(k.base + "/") or e in ros2 for e in rule["key_exprs"])
    # Only the gateway, the lab bridge and the robots' drivers publish ROS 2 topics or declare
    # rmw_zenoh tokens.
    for role in ROLES:
        may = _may(role, PUT, "*/cpt/**") or _may(role, ("liveliness_token",), ROS2_LIVELINESS)
        assert may == (role in ("ros2", "lab", "robots", "router")), role
    assert _may("ros2", PUT, "*/tf/**")
    assert not _may("ros2", PUT, k.cmd("*", "*"))  # it never drives a robot
    # The lab bridge stands in for the world: run control and a run's channels, not the store.
    assert _may("lab", ANSWER, k.run_start("*"))
    assert _may("lab", PUT, k.obs("*", "*"))
    assert _may("lab", ("declare_subscriber",), "*/cpt/**")  # the robots' poses and readings
    assert not any(_may("lab", m, k.vt_write()) for m in ("put", "query"))
    # The robots' drivers: their ROS 2 topics, nothing of the runs.
    assert not _may("robots", PUT, k.obs("*", "*"))
    assert not _may("robots", PUT, k.cmd("*", 0))
    assert not _may("robots", ("declare_subscriber",), k.run_announce("*"))
    # A robot agent is told a run's brief, not its announcement (the source is in it).
    assert _may(AGENT, ("declare_subscriber",), k.run_brief("*"))
    assert not _may(AGENT, ("declare_subscriber",), k.run_announce("*"))
    assert not _may(AGENT, ("query",), k.runs_active("*"))


def _open_router(acl: dict[str, Any]) -> None:
    """Open (and close) a Zenoh router on a loopback ephemeral port with ``acl``: Zenoh checks
    the section's references only here, and refuses to start on a bad one."""
    s = SessionSettings(mode="router", connect=(), listen=("tcp/127.0.0.1:0",), access_control=acl)
    zenoh.open(zenoh_config(s)).close()


def test_zenoh_opens_a_router_with_the_access_control(secure: Path) -> None:
    acl = json.loads((secure / "acl.json").read_text())
    assert acl == access_control(Keys())  # what init wrote is the derived policy, checked
    check_access_control(acl)
    _open_router(acl)


def _broken(acl: dict[str, Any], how: str) -> dict[str, Any]:
    bad = copy.deepcopy(acl)
    if how == "unknown rule":
        bad["policies"][1]["rules"].append("no-such-rule")
    elif how == "unknown subject":
        bad["policies"].append({"id": "ghost", "rules": ["receive"], "subjects": ["nobody"]})
    elif how == "rule id twice":
        bad["rules"].append(dict(bad["rules"][1]))
    elif how == "no subjects":
        bad["policies"][0]["subjects"] = []
    return bad


@pytest.mark.parametrize("how", ["unknown rule", "unknown subject", "rule id twice", "no subjects"])
def test_the_check_refuses_what_zenoh_refuses(how: str) -> None:
    bad = _broken(access_control(Keys()), how)
    expected = {
        "unknown rule": "policy 'world': no rule 'no-such-rule'",
        "unknown subject": "policy 'ghost': no subject 'nobody'",
        "rule id twice": "rules: id 'router-0' twice",
        "no subjects": "policy 'router' names no subjects",
    }[how]
    with pytest.raises(ValueError, match=re.escape(expected)):
        check_access_control(bad)
    zenoh_config(SessionSettings(mode="router", access_control=bad))  # its shape passes ...
    with pytest.raises(zenoh.ZError, match="Access control not enabled"):
        _open_router(bad)  # ... but no router opens with it


def test_certificates_chain_to_the_ca_and_name_their_hosts(secure: Path) -> None:
    ca = x509.load_pem_x509_certificate((secure / "certs" / "ca.pem").read_bytes())
    host = x509.load_pem_x509_certificate((secure / "certs" / "A.pem").read_bytes())
    host.verify_directly_issued_by(ca)
    sans = host.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert ipaddress.ip_address("10.47.0.1") in sans.get_values_for_type(x509.IPAddress)
    assert ipaddress.ip_address("127.0.0.1") in sans.get_values_for_type(x509.IPAddress)
    pub = ca.public_key()
    assert isinstance(pub, ec.EllipticCurvePublicKey)


def test_secrets_are_private_and_the_deployment_loads(secure: Path) -> None:
    for f in [
        *(secure / "secrets").iterdir(),
        secure / "certs" / "ca.key",
        secure / "certs" / "A.key",
    ]:
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    d = load(secure / "deployment.toml")
    assert d.deployment.router == "tls/10.47.0.1:7447"
    assert d.mode == "client"
    users = {}
    for inst in d.instances():
        argv = inst.argv(d)
        users[inst.service] = argv[argv.index("--user") + 1]
        assert "--tls-mtls" in argv
    assert users == {"router": "router", "vt_store": "store", "tracker": "tracker",
                     "world_sim": "world", "robot_agent": AGENT, "viewer": "viewer",
                     "ros2_gateway": "ros2"}  # fmt: skip


def test_security_dir_gives_a_role_its_session(secure: Path) -> None:
    f = session_fields(secure, None, None)
    assert f["auth"]["user"] == "observer"  # read-only unless asked
    assert f["mode"] == "client"
    assert f["connect"] == ("tls/10.47.0.1:7447",)
    assert f["tls"]["connect_certificate"].endswith("A.pem")
    assert session_fields(secure, "operator", "B")["tls"]["connect_certificate"].endswith("B.pem")
    with pytest.raises(SecurityDirError, match="no role"):
        session_fields(secure, "admin", None)
    with pytest.raises(SecurityDirError, match="cpt security init"):
        session_fields(secure / "nope", None, None)


def _grants_of(fleet: Fleet, role: str) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for g in grants(Keys(), fleet)[role]:
        for m in g.messages:
            out.setdefault(m, set()).update(g.keys)
    return out


def test_each_agent_holds_only_its_own_robots_keys() -> None:
    k = Keys()
    fleet: Fleet = {"a": (0, 1), "b": (2, 3)}
    a = _grants_of(fleet, "agent-a")
    assert a["put"] >= {k.cmd("*", 0), k.cmd("*", 1), k.event("*", 0), k.host_cmd("*", "a")}
    robot_keys = {key for key in a["put"] if "/robot/" in key or "/host/" in key}
    assert robot_keys == {
        k.cmd("*", 0), k.cmd("*", 1), k.event("*", 0), k.event("*", 1), k.host_cmd("*", "a")
    }  # fmt: skip
    assert a["liveliness_token"] == {
        k.alive("robot_agent", "a"), k.alive("robot", 0), k.alive("robot", 1)
    }  # fmt: skip
    assert "robot" not in grants(k, fleet)  # no shared robot user any more
    acl = access_control(k, fleet)
    subject = next(s for s in acl["subjects"] if s["id"] == "agent-b")
    assert subject == {"id": "agent-b", "usernames": ["agent-b"], "cert_common_names": ["agent-b"]}
    with pytest.raises(ValueError, match="hosted by both"):
        grants(k, {"a": (0, 1), "b": (1,)})


def test_the_fleet_layout_from_flags() -> None:
    assert parse_fleet(None, None, 4) is None
    assert parse_fleet(["0-1", "x=2,3"], None, 4) == {"robots0-1": (0, 1), "x": (2, 3)}
    assert parse_fleet(None, 3, 8) == {
        "robots0-1": (0, 1),
        "robots2-4": (2, 3, 4),
        "robots5-7": (5, 6, 7),
    }
    with pytest.raises(DeploymentError, match="hosted by both"):
        parse_fleet(["0-1", "1-2"], None, 4)
    with pytest.raises(DeploymentError):
        parse_fleet(["0-1"], 2, 4)


def test_init_gives_each_agent_its_user_certificate_and_instance(tmp_path: Path) -> None:
    layout = init(tmp_path, parse_hosts(["A"]), fleet={"robots0-1": (0, 1), "robots2-3": (2, 3)})
    d = load(tmp_path / "deployment.toml")
    agents = [i for i in d.instances() if i.service == "robot_agent"]
    assert [i.instance for i in agents] == list(layout)
    for inst in agents:
        argv = inst.argv(d)
        user = argv[argv.index("--user") + 1]
        assert user == f"agent-{inst.instance}"
        # its own certificate, after the host's: the one the session uses
        assert argv[len(argv) - 1 - argv[::-1].index("--tls-cert") + 1].endswith(f"{user}.pem")
        assert argv[argv.index("--robots") + 1] == ",".join(map(str, layout[inst.instance]))
        cert = x509.load_pem_x509_certificate((tmp_path / "certs" / f"{user}.pem").read_bytes())
        cn = cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value
        assert cn == user
        assert session_fields(tmp_path, user, None)["tls"]["connect_certificate"].endswith(
            f"{user}.pem"
        )
