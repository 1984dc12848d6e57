"""Where the viewer serves its page: ``HOST:PORT`` parsing and the URL to print (no imports of
the web stack, so ``cpt up`` can print the URL without loading it)."""

from __future__ import annotations

DEFAULT_HTTP = "127.0.0.1:7480"  # loopback only unless told otherwise


def parse_http(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT`` for loopback) -> (host, port); ValueError says what is wrong."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--http expects HOST:PORT, e.g. {DEFAULT_HTTP}, got {text!r}")
    return (host.strip("[]") or "127.0.0.1"), int(port)


def url_of(host: str, port: int) -> str:
    shown = "127.0.0.1" if host in ("", "0.0.0.0") else host
    return f"http://{shown}:{port}/"


def http_of_args(args: list[str]) -> str:
    """The ``--http`` value in a service's argument list (the default if absent)."""
    for i, a in enumerate(args):
        if a == "--http" and i + 1 < len(args):
            return args[i + 1]
        if a.startswith("--http="):
            return a.split("=", 1)[1]
    return DEFAULT_HTTP
