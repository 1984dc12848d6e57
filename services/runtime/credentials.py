"""``--security DIR``: join a secured deployment with the credentials ``cpt security init`` wrote.

``DIR/security.toml`` names the router endpoint, the key root, the CA, each host's certificate
and key, and the directory of role passwords; a session built from it authenticates as one role
(``--role``, default ``observer``: read-only) with that role's password and a host certificate
(mutual TLS), and runs as a Zenoh client (everything through the router, where access control
is enforced). Flags given beside ``--security`` win over what the file says.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

DEFAULT_ROLE = "observer"
INDEX = "security.toml"


class SecurityDirError(ValueError):
    """The security directory is missing or incomplete; the message says what to do."""


def load_index(directory: Path | str) -> dict[str, Any]:
    d = Path(directory)
    try:
        raw = tomllib.loads((d / INDEX).read_text())
    except FileNotFoundError:
        raise SecurityDirError(
            f"{d / INDEX} does not exist; create the directory with `cpt security init {d}`"
        ) from None
    return raw


def session_fields(directory: Path | str, role: str | None, host: str | None) -> dict[str, Any]:
    """``SessionSettings`` fields (as a dict) of ``role`` on ``host`` (default: the first host)."""
    d = Path(directory).resolve()
    raw = load_index(d)
    role = role or DEFAULT_ROLE
    hosts: dict[str, dict[str, str]] = raw.get("hosts", {})
    if not hosts:
        raise SecurityDirError(f"{d / INDEX} lists no hosts")
    name = host or next(iter(hosts))
    if name not in hosts:
        raise SecurityDirError(
            f"no certificate for host {name!r} in {d} (hosts: {', '.join(hosts)})"
        )
    pw_file = d / raw["credentials"] / f"{role}.password"
    if not pw_file.exists():
        roles = sorted(p.stem for p in (d / raw["credentials"]).glob("*.password"))
        raise SecurityDirError(f"no role {role!r} in {d} (roles: {', '.join(roles)})")
    cert, key = str(d / hosts[name]["cert"]), str(d / hosts[name]["key"])
    own = (d / hosts[name]["cert"]).parent / f"{role}.pem"
    connect_cert, connect_key = cert, key
    if own.exists():  # a robot-agent process's own certificate: its ACL subject names it
        connect_cert, connect_key = str(own), str(own.with_suffix(".key"))
    return {
        "mode": "client",
        "connect": (raw["router"],),
        "listen": (),
        "root": raw.get("root", "cpt"),
        "tls": {
            "root_ca_certificate": str(d / raw["ca"]),
            "connect_certificate": connect_cert,
            "connect_private_key": connect_key,
            "listen_certificate": cert,
            "listen_private_key": key,
            "enable_mtls": True,
        },
        "auth": {"user": role, "password": pw_file.read_text().strip()},
    }
