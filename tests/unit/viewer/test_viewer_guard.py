"""The viewer's Host and Origin check (services/viewer/guard.py): loopback only unless the
deployment names more, a token for those, 421 for a foreign Host, 403 for a foreign Origin."""

from __future__ import annotations

import pytest

from services.viewer.guard import Guard, host_name, is_loopback


@pytest.mark.parametrize(
    ("text", "name"),
    [
        ("127.0.0.1:7480", "127.0.0.1"),
        ("localhost", "localhost"),
        ("LOCALHOST.:80", "localhost"),
        ("[::1]:7480", "::1"),
        ("[::1]", "::1"),
        ("lab.example", "lab.example"),
        ("", None),
        ("a b", None),
        ("evil.example@127.0.0.1", None),
        ("127.0.0.1:99999", None),
        ("[::1]x", None),
    ],
)
def test_host_names(text: str, name: str | None) -> None:
    assert host_name(text) == name


def test_loopback_names_and_addresses() -> None:
    assert all(is_loopback(n) for n in ("localhost", "127.0.0.1", "127.8.9.10", "::1"))
    assert not any(is_loopback(n) for n in ("10.0.0.1", "0.0.0.0", "localhost.evil", "evil"))


def test_loopback_only_by_default() -> None:
    g = Guard()
    assert g.check("127.0.0.1:7480", None).status == 200
    assert g.check("localhost:7480", "http://localhost:7480").status == 200
    assert g.check("[::1]:7480", "http://127.0.0.1:7480").status == 200
    # DNS rebinding: the attacker's name resolved to 127.0.0.1, the Host header still says it.
    assert g.check("evil.example:7480", None).status == 421
    assert g.check(None, None).status == 421
    # A foreign page's fetch or WebSocket carries its origin.
    assert g.check("127.0.0.1:7480", "http://evil.example").status == 403
    assert g.check("127.0.0.1:7480", "null").status == 403
    assert g.check("127.0.0.1:7480", "garbage").status == 403


def test_more_names_need_a_token() -> None:
    with pytest.raises(ValueError, match="token"):
        Guard(frozenset({"lab.example"}))
    g = Guard(frozenset({"lab.example"}), token="s3cret")
    assert g.check("lab.example:7480", None).status == 403
    assert g.check("lab.example:7480", None, query_token="wrong").status == 403
    first = g.check("lab.example:7480", None, query_token="s3cret")
    assert (first.status, first.set_cookie) == (200, True)
    assert g.check("lab.example", "http://lab.example", cookie_token="s3cret").status == 200
    assert g.check("lab.example", "http://evil.example", cookie_token="s3cret").status == 403
    assert g.check("other.example", None, cookie_token="s3cret").status == 421
    assert g.check("127.0.0.1:7480", None).status == 200  # loopback needs no token
