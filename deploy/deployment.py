"""Deployment files: which services run, how many, with which arguments, on which bus.

A deployment is a TOML file (``deploy/deployments/local.toml`` is the one-machine default)::

    [deployment]
    root = "cpt"                        # key root of every service
    router = "tcp/127.0.0.1:7447"       # the router's endpoint: it listens, the others connect
    # router_listen = ["tcp/0.0.0.0:7447"]  # optional: what the router listens on instead
    mode = "peer"                       # session mode of the services (peer: direct links;
                                        # default client once [security] authenticates)

    [security]                          # optional: Zenoh TLS / user-password / access control
    tls_ca = "certs/ca.pem"             # paths are relative to this file

    [services.vt_store]                 # one table per service, started in file order
    module = "services.vt_store"        # run as: python -m <module>
    ids = ["vt0", "vt1", "vt2"]         # one process per id (or: count = 3, id_prefix = "vt")
    args = ["--data", "runs/vt_store/{id}.sqlite"]   # {id} is replaced by the instance id

Every child also gets the shared session flags (``--id --root --mode --connect`` and the
security flags), so a service's ``__main__`` only has to use ``services.runtime.add_session_args``.
The service named ``router`` is started first and gets ``--listen <router>`` instead of
``--connect``; the others start once its liveliness token is seen.
"""

from __future__ import annotations

import importlib.util
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from deploy.security.policy import ROLES, SERVICE_ROLES
from protocol.keys import DEFAULT_ROOT, check_id
from services.runtime.endpoints import parse_endpoint
from services.runtime.settings import DEFAULT_ROUTER_ENDPOINT

DEFAULT_FILE = Path(__file__).resolve().parent / "deployments" / "local.toml"
ROUTER = "router"


class DeploymentError(ValueError):
    """A deployment file or override that cannot be run, with the reason."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Bus(_Strict):
    root: str = DEFAULT_ROOT
    router: str = DEFAULT_ROUTER_ENDPOINT
    # What the router listens on, if not just ``router`` (e.g. ["tcp/0.0.0.0:7447"] to accept
    # other machines while local services still connect to tcp/127.0.0.1:7447).
    router_listen: list[str] | None = None
    # None: "peer" on an open bus, "client" once [security] authenticates (see Deployment).
    mode: Literal["peer", "client"] | None = None
    lease_ms: int | None = Field(default=None, ge=100)


class Security(_Strict):
    """Passed to children as the runtime's security flags (see docs/runtime.md)."""

    tls_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    mtls: bool = False
    user: str | None = None
    password_file: str | None = None
    auth_dictionary: str | None = None  # router only: the user:password lines it accepts
    access_control: str | None = None  # router only: JSON of Zenoh's access_control section
    zenoh_config: str | None = None  # a Zenoh JSON5 file every child uses as its base
    # A directory of <role>.password files (cpt security init): each service authenticates as
    # its own role (Service.role, else by its name: deploy.security.policy.SERVICE_ROLES).
    credentials: str | None = None

    @property
    def authenticates(self) -> bool:
        """Sessions must prove who they are (user/password or a TLS certificate)."""
        return bool(
            self.user
            or self.credentials
            or self.auth_dictionary
            or self.access_control
            or self.tls_cert
        )

    def role_flags(self, role: str | None) -> list[str]:
        """``--user/--password-file`` of ``role`` from the credentials directory, and the role's
        own certificate (``<role>.pem`` beside the host's, as ``cpt security init`` writes one
        per robot-agent process) when there is one; given after the host's, it wins."""
        if self.credentials is None or role is None:
            return []
        out = ["--user", role, "--password-file", str(Path(self.credentials) / f"{role}.password")]
        if self.tls_cert is not None:
            own = Path(self.tls_cert).parent / f"{role}.pem"
            if own.exists():
                out += ["--tls-cert", str(own), "--tls-key", str(own.with_suffix(".key"))]
        return out

    def flags(self, *, router: bool) -> list[str]:
        out: list[str] = []
        for name, flag in (
            ("tls_ca", "--tls-ca"),
            ("tls_cert", "--tls-cert"),
            ("tls_key", "--tls-key"),
            ("user", "--user"),
            ("password_file", "--password-file"),
            ("zenoh_config", "--zenoh-config"),
        ):
            if (value := getattr(self, name)) is not None:
                out += [flag, value]
        if self.mtls:
            out.append("--tls-mtls")
        if router and self.auth_dictionary:
            out += ["--auth-dictionary", self.auth_dictionary]
        if router and self.access_control:
            out += ["--access-control", self.access_control]
        return out


class Service(_Strict):
    module: str
    ids: list[str] | None = None
    count: int | None = Field(default=None, ge=0, le=1024)
    id_prefix: str = ""
    args: list[str] = Field(default_factory=list)
    instance_args: dict[str, list[str]] = Field(default_factory=dict)  # id -> extra args
    env: dict[str, str] = Field(default_factory=dict)
    ready_timeout_s: float = Field(default=60.0, gt=0)
    shutdown_s: float = Field(default=5.0, gt=0)
    restart: bool = True
    role: str | None = None  # with [security] credentials: the user it authenticates as
    # The service name in its liveliness token, if not this table's name (e.g. a second
    # router table whose processes announce themselves as alive/router/<id>).
    alive_as: str | None = None

    @model_validator(mode="after")
    def _ids_or_count(self) -> Service:
        if self.ids is not None and self.count is not None:
            raise ValueError("give either ids or count, not both")
        return self

    def instance_ids(self) -> list[str]:
        if self.ids is not None:
            return list(self.ids)
        if self.count is not None:
            return [f"{self.id_prefix}{i}" for i in range(self.count)]
        return ["0"]


class Deployment(_Strict):
    deployment: Bus = Bus()
    security: Security = Security()
    services: dict[str, Service] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _secured_means_clients(self) -> Deployment:
        """A secured bus routes everything through the router. Zenoh peers open direct links
        to each other, which neither the router's user/password dictionary nor its access
        control sees: with authentication, two peers refuse each other's links and the router
        does not relay between peers, so services ran but never saw each other (and
        ``cpt up`` never printed ``ready``). Unset, the mode follows the security; asked for
        explicitly, peers beside authentication are refused with the reason."""
        bus = self.deployment
        if bus.mode is None:
            mode = "client" if self.security.authenticates else "peer"
            object.__setattr__(self, "deployment", bus.model_copy(update={"mode": mode}))
        elif bus.mode == "peer" and self.security.authenticates:
            raise ValueError(
                "mode = 'peer' with [security] authentication: peers link to each other directly, "
                "past the router's authentication and access control, and refuse each other; "
                "use mode = 'client' (the default when [security] authenticates)"
            )
        return self

    @property
    def mode(self) -> Literal["peer", "client"]:
        return self.deployment.mode or "peer"

    def instances(self) -> list[Instance]:
        """Every process to run, the router first, then the services in file order."""
        names = sorted(self.services, key=lambda n: n != ROUTER)  # stable: file order otherwise
        return [
            Instance(name, i, self.services[name])
            for name in names
            for i in self.services[name].instance_ids()
        ]


class Instance:
    """One process of a deployment: service name, instance id, and how to start it."""

    def __init__(self, service: str, instance: str, spec: Service) -> None:
        self.service = service
        self.instance = instance
        self.spec = spec

    @property
    def label(self) -> str:
        return f"{self.service}/{self.instance}"

    def argv(self, d: Deployment) -> list[str]:
        """The child's command line after ``python -m``."""
        is_router = self.service == ROUTER
        args = [a.replace("{id}", self.instance) for a in self.spec.args]
        args += [
            a.replace("{id}", self.instance) for a in self.spec.instance_args.get(self.instance, [])
        ]
        bus = d.deployment
        session = ["--id", self.instance, "--root", bus.root]
        if is_router:
            session += ["--listen", ",".join(bus.router_listen or [bus.router])]
        else:
            session += ["--mode", d.mode, "--connect", bus.router]
        if bus.lease_ms is not None:
            session += ["--lease-ms", str(bus.lease_ms)]
        sec = d.security.flags(router=is_router) + d.security.role_flags(self.role)
        return [self.spec.module, *session, *sec, *args]

    @property
    def role(self) -> str | None:
        role = self.spec.role or SERVICE_ROLES.get(self.service)
        return None if role is None else role.replace("{id}", self.instance)


def local_endpoint(listen: str) -> str:
    """Where a process on the router's machine connects to reach a router listening on
    ``listen``: a wildcard address (0.0.0.0, [::]) becomes loopback, a specific one stays."""
    ep = parse_endpoint(listen)
    return listen if ep is None else str(ep.local)


def reaches(endpoint: str, listen: list[str]) -> bool:
    """Does connecting to ``endpoint`` reach a router on this machine listening on ``listen``?
    A wildcard listen (0.0.0.0, [::]) is reached at any of the machine's addresses."""
    want = parse_endpoint(endpoint)
    if want is None:
        return endpoint in listen
    for text in listen:
        ep = parse_endpoint(text)
        same_port = ep is not None and (ep.proto, ep.port) == (want.proto, want.port)
        if same_port and ep is not None and (ep.wildcard or ep.host == want.host):
            return True
    return False


def load(path: Path | str | None = None) -> Deployment:
    """Read and check a deployment file; relative paths in [security] are made absolute."""
    file = Path(path) if path is not None else DEFAULT_FILE
    try:
        raw = tomllib.loads(file.read_text())
    except FileNotFoundError:
        raise DeploymentError(f"no deployment file {file}") from None
    except tomllib.TOMLDecodeError as exc:
        raise DeploymentError(f"{file} is not valid TOML: {exc}") from None
    sec = raw.get("security")
    if isinstance(sec, dict):
        for key, value in list(sec.items()):
            if isinstance(value, str) and key not in ("user",):
                sec[key] = str((file.parent / value).resolve())
    try:
        d = Deployment.model_validate(raw)
    except ValidationError as exc:
        raise DeploymentError(f"{file}: {_explain(exc)}") from None
    check(d, str(file))
    return d


def check(d: Deployment, where: str = "deployment") -> None:
    """Refuse what cannot run: unknown modules, bad ids, services that would wait for a router
    where it does not listen. Never fake a missing service."""
    bus = d.deployment
    if ROUTER in d.services and bus.router_listen and not reaches(bus.router, bus.router_listen):
        raise DeploymentError(
            f"{where}: the router listens on {', '.join(bus.router_listen)} but the services "
            f"would connect to {bus.router}, where nothing listens; give router = one of "
            f"the listen endpoints (or let `cpt up --router-listen` choose it)"
        )
    for name, spec in d.services.items():
        if d.security.credentials and not (spec.role or name in SERVICE_ROLES):
            raise DeploymentError(
                f"{where}: service {name} has no role to authenticate as; set role = one of "
                f"{', '.join(ROLES)}"
            )
        try:
            check_id(name, "service")
            for i in spec.instance_ids():
                check_id(i, f"id of {name}")
        except ValueError as exc:
            raise DeploymentError(f"{where}: {exc}") from None
        if importlib.util.find_spec(spec.module) is None:
            raise DeploymentError(f"{where}: service {name}: module {spec.module} does not exist")
        ids = spec.instance_ids()
        if len(set(ids)) != len(ids):
            raise DeploymentError(f"{where}: service {name} has duplicate ids {ids}")


def robots_instance_id(spec: str) -> str:
    """An instance id for a robot_agent hosting ``spec`` (``4-7`` -> ``robots4-7``)."""
    return "robots" + re.sub(r"[^A-Za-z0-9_-]", "_", spec.replace(",", "_").replace(" ", ""))


def override(
    d: Deployment,
    *,
    only: list[str] | None = None,
    router: str | None = None,
    router_listen: list[str] | None = None,
    connect: str | None = None,
    root: str | None = None,
    mode: str | None = None,
    robots: str | None = None,
    counts: dict[str, int] | None = None,
    host: str | None = None,
    viewer_http: str | None = None,
) -> Deployment:
    """Apply ``cpt up`` flags. ``connect`` joins an existing router: no router is started and the
    services default to client mode (every link through that router, nothing to open here)."""
    data: dict[str, Any] = d.model_dump()
    bus = data["deployment"]
    if router is not None:
        bus["router"] = router
        bus["router_listen"] = None
    if router_listen:
        bus["router_listen"] = list(router_listen)
        if router is None and not reaches(bus["router"], list(router_listen)):
            # Local children connect where the router really listens (with
            # --router-listen tcp/<address>:7447 they used to wait on 127.0.0.1 forever).
            bus["router"] = local_endpoint(router_listen[0])
    if connect is not None:
        bus["router"] = connect
        bus["mode"] = mode or "client"
        data["services"].pop(ROUTER, None)
    if mode is not None:
        bus["mode"] = mode
    if root is not None:
        bus["root"] = root
    if host is not None:
        # This machine's certificate from the same directory (cpt security init writes
        # certs/<host>.pem and .key for every host).
        sec = data["security"]
        if not sec.get("tls_cert"):
            raise DeploymentError("--host: the deployment has no [security] tls_cert")
        certs = Path(sec["tls_cert"]).parent
        pem, key = certs / f"{check_id(host, 'host')}.pem", certs / f"{host}.key"
        if not pem.exists() or not key.exists():
            raise DeploymentError(f"--host {host}: no {pem} and {key}")
        sec["tls_cert"], sec["tls_key"] = str(pem), str(key)
    services: dict[str, Any] = data["services"]
    for name, n in (counts or {}).items():
        if name not in services:
            raise DeploymentError(
                f"--count {name}=...: no service {name} in the deployment ({', '.join(services)})"
            )
        spec = services[name]
        if not spec["id_prefix"] and spec["ids"]:
            # keep the ids' style: vt0, vt1 -> vt
            stem = spec["ids"][0].rstrip("0123456789")
            spec["id_prefix"] = stem if all(i.startswith(stem) for i in spec["ids"]) else ""
        spec["ids"], spec["count"] = None, n
    if robots is not None:
        if "robot_agent" not in services:
            raise DeploymentError("--robots: the deployment has no robot_agent service")
        agent = services["robot_agent"]
        rid = robots_instance_id(robots)
        agent["args"] = _without_flag(agent["args"], "--robots")
        agent["ids"], agent["count"] = [rid], None
        agent["instance_args"] = {rid: ["--robots", robots]}
    if viewer_http == "off":
        services.pop("viewer", None)  # batch commands' embedded deployments: nobody watches
    elif viewer_http is not None and "viewer" in services:
        viewer = services["viewer"]
        viewer["args"] = [*_without_flag(viewer["args"], "--http"), "--http", viewer_http]
    if only:
        unknown = [s for s in only if s not in services]
        if unknown:
            raise DeploymentError(
                f"--only: no service {', '.join(unknown)} in the deployment ({', '.join(services)})"
            )
        data["services"] = {k: v for k, v in services.items() if k in only}
    try:
        out = Deployment.model_validate(data)
    except ValidationError as exc:
        raise DeploymentError(_explain(exc)) from None
    check(out)
    return out


def _without_flag(args: list[str], flag: str) -> list[str]:
    out, skip = [], False
    for a in args:
        if skip:
            skip = False
            continue
        if a == flag:
            skip = True
            continue
        if not a.startswith(flag + "="):
            out.append(a)
    return out


def _explain(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:5])
