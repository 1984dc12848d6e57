"""Why a session could not open: nothing listens there, or a router listens and refused us.

Zenoh reports both as "Unable to connect". They need different answers: with nothing there the
operator starts a router (or a command may start its own, embedded); with a router that accepts
the TCP connection but not the session, the deployment is secured (TLS, user/password) and the
session's credentials are missing or wrong, and starting anything else would hide that (``cpt run``
once started an embedded deployment beside a secured one, and ``cpt status``
blamed a missing router).
"""

from __future__ import annotations

import socket

from services.runtime.endpoints import parse_endpoint


class SessionRefused(ConnectionError):
    """A router listens at the endpoint but refused the session (credentials missing/wrong)."""


def listening(endpoint: str, timeout_s: float = 1.0) -> bool:
    """Something accepts TCP connections at a ``tcp/`` or ``tls/`` endpoint (a wildcard
    address is tried on loopback)."""
    ep = parse_endpoint(endpoint)
    if ep is None or ep.proto not in ("tcp", "tls") or ep.port == 0:
        return False
    try:
        with socket.create_connection((ep.local.host.strip("[]"), ep.port), timeout=timeout_s):
            return True
    except OSError:
        return False


def open_failure(
    mode: str, connect: tuple[str, ...], listen: tuple[str, ...], cause: object, secured: bool
) -> ConnectionError:
    """The error to raise when ``zenoh.open`` failed, saying which of the two it was."""
    where = f"a Zenoh {mode} session (connect {list(connect)}, listen {list(listen)})"
    answering = [e for e in connect if listening(e)]
    if answering:
        creds = (
            "these credentials were refused" if secured else "this session showed no credentials"
        )
        return SessionRefused(
            f"refused: a router at {', '.join(answering)} accepts connections but refused "
            f"{where}: it is secured (TLS and/or user/password) and {creds}; pass the "
            "deployment's credentials (--security DIR from `cpt security init`, with --role)"
        )
    return ConnectionError(
        f"could not open {where}: {cause}; is a router running? start one with: "
        "python -m services.runtime.router (or `cpt up`)"
    )
