"""Which HTTP requests the viewer answers: a Host and Origin check against DNS rebinding.

A page on any web site can make a browser send requests to ``http://127.0.0.1:7480/`` (and, by
DNS rebinding, read the answers: the attacker's name resolves to 127.0.0.1, so the browser sees a
same-origin request with ``Host: attacker.example``). So the viewer answers only requests whose
``Host`` names it by a loopback name or address (``localhost``, ``127.0.0.0/8``, ``::1``) or by a
name the deployment allows (``--allow-host``), and whose ``Origin``, if the browser sent one
(every cross-site fetch and every WebSocket carries it), is such a host too:

- a foreign ``Host``: 421 Misdirected Request (this server is not that name);
- a foreign ``Origin``: 403 Forbidden;
- a request by an allowed name that is not loopback must carry the deployment's token (``--token-
  file``): ``?token=<t>`` once (answered with a cookie) or the cookie itself, else 403. A viewer
  allowing other names refuses to start without a token.

Pure: the aiohttp middleware in services/viewer/web.py feeds it the headers.
"""

from __future__ import annotations

import hmac
import ipaddress
from dataclasses import dataclass
from urllib.parse import urlsplit

TOKEN_COOKIE = "cpt_viewer_token"
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain", "ip6-localhost"})


@dataclass(frozen=True, slots=True)
class Verdict:
    status: int  # 200: answer it; 403 or 421: refuse
    reason: str
    set_cookie: bool = False  # the token came in the query: hand it back as a cookie


@dataclass(frozen=True, slots=True)
class Guard:
    allowed_hosts: frozenset[str] = frozenset()  # names beside loopback (lower case, no port)
    token: str | None = None

    def __post_init__(self) -> None:
        if self.allowed_hosts and not self.token:
            raise ValueError(
                "the viewer allows hosts beyond loopback "
                f"({', '.join(sorted(self.allowed_hosts))}) but has no token: give --token-file"
            )

    def check(
        self,
        host: str | None,
        origin: str | None,
        query_token: str | None = None,
        cookie_token: str | None = None,
    ) -> Verdict:
        name = host_name(host or "")
        if name is None or not (is_loopback(name) or name in self.allowed_hosts):
            return Verdict(421, f"this viewer does not serve the host {host!r}")
        if origin is not None and origin != "null":
            oname = host_name(urlsplit(origin).netloc) if "://" in origin else None
            if oname is None or not (is_loopback(oname) or oname in self.allowed_hosts):
                return Verdict(403, f"requests from the origin {origin!r} are not allowed")
        elif origin == "null":
            return Verdict(403, "requests from an opaque origin are not allowed")
        if is_loopback(name):
            return Verdict(200, "loopback")
        assert self.token is not None
        if cookie_token is not None and hmac.compare_digest(cookie_token, self.token):
            return Verdict(200, "token")
        if query_token is not None and hmac.compare_digest(query_token, self.token):
            return Verdict(200, "token", set_cookie=True)
        return Verdict(403, f"a request by the name {name!r} needs the viewer's token")


def host_name(hostport: str) -> str | None:
    """The lower-case name or address of a ``Host`` value (``name[:port]``, ``[v6][:port]``);
    None if it is not one."""
    text = hostport.strip().lower()
    if not text or any(c in text for c in "/@?#\\ "):
        return None
    if text.startswith("["):
        end = text.find("]")
        if end < 0 or (text[end + 1 :] and not _port(text[end + 1 :])):
            return None
        return text[1:end]
    name, sep, port = text.rpartition(":")
    if sep and ":" not in name:
        return name.rstrip(".") if name and _port(":" + port) else None
    return text.rstrip(".")


def _port(text: str) -> bool:
    return text.startswith(":") and text[1:].isdigit() and int(text[1:]) <= 65535


def is_loopback(name: str) -> bool:
    if name.rstrip(".") in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False
