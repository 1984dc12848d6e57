"""Session settings: how one process joins the bus, and the same command-line flags for every service.

``SessionSettings`` is the one description of a Zenoh session: mode, endpoints, key root, lease and
the security sections (TLS, user/password authentication, access control). Security settings are
not interpreted here; they are passed through to Zenoh's own configuration paths, so a deployment
secures the bus by configuration alone (Zenoh's JSON5 config reference documents the semantics).

Precedence when building the Zenoh config: a Zenoh JSON5 file (``config_file``) is the base, then
the named fields below, then ``extra`` (raw ``path -> value`` pairs, e.g.
``{"transport/link/tx/lease": 2000}``) last.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from protocol.codec import MAX_PAYLOAD_BYTES
from protocol.keys import DEFAULT_ROOT, Keys, check_id
from services.runtime.credentials import session_fields

Mode = Literal["router", "peer", "client"]
PEER_LISTEN = ("tcp/127.0.0.1:0",)  # what a peer listens on unless told

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"  # Zenoh's usual port, loopback only
# Zenoh reassembles a fragmented message up to ``transport/link/rx/max_message_size`` (default
# 1 GiB) before anyone looks at it: a 256 MiB payload reached every replica and grew each by
# 300 MB before the codec's 4 MiB check refused it. Every session the project opens (routers
# included) drops what is larger than the codec's limit plus room for the key expression and
# the message's own headers, at the link, before it is assembled in full.
TRANSPORT_HEADROOM_BYTES = 64 * 1024
MAX_MESSAGE_BYTES = MAX_PAYLOAD_BYTES + TRANSPORT_HEADROOM_BYTES
# One batch on a link (Zenoh's default and maximum, 65535): the receive buffer holds one batch,
# a larger message travels as fragments of it, reassembled up to MAX_MESSAGE_BYTES.
BATCH_BYTES = 65_535


class TlsSettings(BaseModel):
    """Zenoh ``transport/link/tls/*``: used by ``tls/HOST:PORT`` endpoints (and ``quic/``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    root_ca_certificate: str | None = None  # PEM file that signs the other side's certificate
    listen_certificate: str | None = None  # PEM of this process when it listens
    listen_private_key: str | None = None
    connect_certificate: str | None = None  # PEM of this process when it connects (mTLS)
    connect_private_key: str | None = None
    enable_mtls: bool | None = None
    verify_name_on_connect: bool | None = None


class AuthSettings(BaseModel):
    """Zenoh ``transport/auth/usrpwd/*``: user/password authentication of every link."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    user: str | None = None
    password: str | None = None
    # "user:password" lines; a router checks incoming sessions against it.
    dictionary_file: str | None = None


class SessionSettings(BaseModel):
    """Everything a process needs to open its Zenoh session."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Mode = "peer"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    # Peers listen on a loopback ephemeral port by default so a one-machine deployment never
    # opens a port on the network; pass e.g. tcp/0.0.0.0:0 to accept direct links from other hosts.
    # A client has every link through its router and listens nowhere unless given endpoints. An
    # empty tuple is passed to Zenoh as an empty list: no listener at all (left out, Zenoh's own
    # default would apply, which for a peer is every interface).
    listen: tuple[str, ...] = PEER_LISTEN
    root: str = DEFAULT_ROOT
    multicast_scouting: bool = False
    # Link lease, ms: a hung (not crashed) process is declared dead after about one lease.
    lease_ms: int | None = Field(default=None, ge=100, le=600_000)
    # How long a client/peer keeps trying its connect endpoints at start; -1 = forever.
    connect_timeout_ms: int | None = Field(default=None, ge=-1)
    config_file: str | None = None  # a Zenoh JSON5 config used as the base
    tls: TlsSettings = TlsSettings()
    auth: AuthSettings = AuthSettings()
    access_control: dict[str, Any] | None = None  # Zenoh's ``access_control`` section as is
    extra: dict[str, Any] = Field(default_factory=dict)  # raw Zenoh config path -> JSON value

    @model_validator(mode="before")
    @classmethod
    def _client_listens_nowhere(cls, data: Any) -> Any:
        if isinstance(data, dict) and "listen" not in data and data.get("mode") == "client":
            return {**data, "listen": ()}
        return data

    @property
    def keys(self) -> Keys:
        return Keys(self.root)

    def zenoh_pairs(self) -> list[tuple[str, Any]]:
        """The ``(config path, value)`` pairs applied on top of the base file, in order."""
        pairs: list[tuple[str, Any]] = [
            ("mode", self.mode),
            ("scouting/multicast/enabled", self.multicast_scouting),
            ("transport/link/rx/max_message_size", MAX_MESSAGE_BYTES),
            ("transport/link/rx/buffer_size", BATCH_BYTES),
            ("transport/link/tx/batch_size", BATCH_BYTES),
        ]
        if self.connect:
            pairs.append(("connect/endpoints", list(self.connect)))
        pairs.append(("listen/endpoints", list(self.listen)))
        if self.lease_ms is not None:
            pairs.append(("transport/link/tx/lease", self.lease_ms))
        if self.connect_timeout_ms is not None:
            pairs.append(("connect/timeout_ms", self.connect_timeout_ms))
        for name, value in self.tls.model_dump(exclude_none=True).items():
            pairs.append((f"transport/link/tls/{name}", value))
        for name, value in self.auth.model_dump(exclude_none=True).items():
            pairs.append((f"transport/auth/usrpwd/{name}", value))
        if self.access_control is not None:
            pairs.append(("access_control", self.access_control))
        pairs.extend(self.extra.items())
        return pairs

    def zenoh_json(self) -> str:
        """The overrides as one JSON document (for logs and for ``cpt`` to show; no secrets)."""
        shown = {k: ("***" if k.endswith("password") else v) for k, v in self.zenoh_pairs()}
        return json.dumps(shown, sort_keys=True)


# -- command line -----------------------------------------------------------------------------


class _RenamedFlag(argparse.Action):
    """The session flag that was ``--config``: refuse it saying where it went."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object, **__: object) -> None:
        parser.error(
            "--config is an experiment TOML file (cpt run / campaign / sweep ...); "
            "a Zenoh JSON5 config file is --zenoh-config FILE"
        )


def add_session_args(parser: argparse.ArgumentParser, *, default_id: str = "0") -> None:
    """Add the flags every service shares: --mode --connect --listen --root --id --zenoh-config ..."""
    g = parser.add_argument_group("bus (Zenoh session)")
    g.add_argument(
        "--mode",
        choices=["router", "peer", "client"],
        default=None,
        help="session mode (default peer)",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable or comma-separated (default {DEFAULT_ROUTER_ENDPOINT}; 'none' for no endpoint)",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on, repeatable or comma-separated (default tcp/127.0.0.1:0; 'none' for none)",
    )
    g.add_argument(
        "--root", default=None, help=f"key root of the deployment (default {DEFAULT_ROOT})"
    )
    g.add_argument(
        "--id", default=default_id, help=f"instance id of this service (default {default_id})"
    )
    g.add_argument(
        "--zenoh-config",
        default=None,
        metavar="FILE",
        help="Zenoh JSON5 config file used as the base",
    )
    # ``--config`` is the experiments' TOML (cpt run / campaign ...): one flag, one meaning.
    g.add_argument("--config", action=_RenamedFlag, help=argparse.SUPPRESS)
    g.add_argument(
        "--lease-ms", type=int, default=None, help="link lease in ms (hang detection time)"
    )
    g.add_argument(
        "--connect-timeout-ms",
        type=int,
        default=None,
        help="how long to retry connect at start; -1 forever",
    )
    g.add_argument("--tls-ca", default=None, metavar="PEM", help="TLS root CA certificate")
    g.add_argument(
        "--tls-cert", default=None, metavar="PEM", help="TLS certificate (listen and connect)"
    )
    g.add_argument(
        "--tls-key", default=None, metavar="PEM", help="TLS private key (listen and connect)"
    )
    g.add_argument("--tls-mtls", action="store_true", default=None, help="require mutual TLS")
    g.add_argument("--user", default=None, help="Zenoh user/password authentication: user name")
    g.add_argument(
        "--password-file",
        default=None,
        metavar="FILE",
        help="file holding the password (kept out of ps)",
    )
    g.add_argument(
        "--auth-dictionary",
        default=None,
        metavar="FILE",
        help="user:password lines checked by a router",
    )
    g.add_argument(
        "--access-control",
        default=None,
        metavar="FILE",
        help="JSON file: Zenoh's access_control section",
    )
    g.add_argument(
        "--zenoh",
        action="append",
        default=None,
        metavar="PATH=JSON",
        help="raw Zenoh config override, e.g. transport/link/tx/lease=2000 (repeatable)",
    )
    g.add_argument(
        "--security",
        default=None,
        metavar="DIR",
        help="join the secured deployment of DIR (made by `cpt security init DIR`)",
    )
    g.add_argument(
        "--role",
        default=None,
        help="with --security: the role to authenticate as (default observer: read-only)",
    )
    g.add_argument(
        "--host", default=None, help="with --security: whose certificate (default the first host)"
    )
    g.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING, ERROR")


def _endpoints(values: list[str] | None) -> tuple[str, ...] | None:
    if values is None:
        return None
    out = [e.strip() for v in values for e in v.split(",") if e.strip()]
    return () if out == ["none"] else tuple(out)


def settings_from_args(
    args: argparse.Namespace, base: SessionSettings | None = None
) -> SessionSettings:
    """Settings from the flags of ``add_session_args``; flags not given keep ``base``'s values."""
    base = base or SessionSettings()
    if getattr(args, "security", None):
        fields = session_fields(args.security, args.role, args.host)
        base = SessionSettings.model_validate(base.model_dump() | fields)
    check_id(args.id, "instance id")
    update: dict[str, Any] = {}
    if args.mode is not None:
        update["mode"] = args.mode
    if (connect := _endpoints(args.connect)) is not None:
        update["connect"] = connect
    if (listen := _endpoints(args.listen)) is not None:
        update["listen"] = listen
    elif update.get("mode") == "client" and base.listen == PEER_LISTEN:
        update["listen"] = ()  # a client listens nowhere unless asked
    if args.root is not None:
        update["root"] = args.root
    if args.zenoh_config is not None:
        update["config_file"] = args.zenoh_config
    if args.lease_ms is not None:
        update["lease_ms"] = args.lease_ms
    if args.connect_timeout_ms is not None:
        update["connect_timeout_ms"] = args.connect_timeout_ms
    tls = base.tls.model_dump()
    for flag, names in (
        ("tls_ca", ["root_ca_certificate"]),
        ("tls_cert", ["listen_certificate", "connect_certificate"]),
        ("tls_key", ["listen_private_key", "connect_private_key"]),
        ("tls_mtls", ["enable_mtls"]),
    ):
        if getattr(args, flag) is not None:
            tls.update(dict.fromkeys(names, getattr(args, flag)))
    update["tls"] = TlsSettings(**tls)
    auth = base.auth.model_dump()
    if args.user is not None:
        auth["user"] = args.user
    if args.password_file is not None:
        auth["password"] = Path(args.password_file).read_text().strip()
    if args.auth_dictionary is not None:
        auth["dictionary_file"] = args.auth_dictionary
    update["auth"] = AuthSettings(**auth)
    if args.access_control is not None:
        update["access_control"] = json.loads(Path(args.access_control).read_text())
    extra = dict(base.extra)
    for item in args.zenoh or []:
        path, sep, raw = item.partition("=")
        if not sep or not path:
            raise SystemExit(f"--zenoh expects PATH=JSON, got {item!r}")
        try:
            extra[path] = json.loads(raw)
        except json.JSONDecodeError:
            extra[path] = raw  # a bare word is a string
    update["extra"] = extra
    merged = base.model_dump() | update
    settings = SessionSettings.model_validate(merged)
    settings.keys  # noqa: B018 -- validates the root now, with a readable error
    return settings
