"""Zenoh endpoints (``<proto>/<host>:<port>``) as values: parsed once, here, never split by hand.

Endpoints are not keys, but they share the slash; one parser keeps both readable and lets the
key-contract check (no ``split('/')`` outside ``protocol/``) hold everywhere else.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_ENDPOINT = re.compile(r"^(?P<proto>[a-z0-9+-]+)/(?P<host>.+):(?P<port>\d+)$")
WILDCARDS = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]", "::": "::1"}


@dataclass(frozen=True)
class Endpoint:
    proto: str
    host: str  # as written (IPv6 in brackets)
    port: int

    def __str__(self) -> str:
        return f"{self.proto}/{self.host}:{self.port}"

    @property
    def wildcard(self) -> bool:
        """Listening on every address of the machine."""
        return self.host in WILDCARDS

    @property
    def local(self) -> Endpoint:
        """Where a process on the same machine connects to reach a listener on this endpoint:
        a wildcard address becomes loopback, a specific one stays."""
        return Endpoint(self.proto, WILDCARDS.get(self.host, self.host), self.port)

    def with_proto(self, proto: str) -> Endpoint:
        return Endpoint(proto, self.host, self.port)


def parse_endpoint(text: str) -> Endpoint | None:
    """``tcp/10.0.0.5:7447`` -> Endpoint; None for what has no host:port (e.g. unix sockets)."""
    m = _ENDPOINT.match(text.strip())
    if m is None:
        return None
    return Endpoint(m["proto"], m["host"], int(m["port"]))
