"""The viewer in the default deployment: where it serves, what ``cpt up`` prints, how to move it."""

from __future__ import annotations

import pytest

from deploy.deployment import load, override
from deploy.up import viewer_url
from services.viewer.address import http_of_args, parse_http, url_of


def test_the_default_deployment_serves_the_page_on_loopback_7480() -> None:
    d = load()
    assert "viewer" in d.services
    assert viewer_url(d) == "http://127.0.0.1:7480/"
    (inst,) = [i for i in d.instances() if i.service == "viewer"]
    argv = inst.argv(d)
    assert argv[0] == "services.viewer"
    assert argv[argv.index("--http") + 1] == "127.0.0.1:7480"


def test_viewer_http_moves_or_removes_it() -> None:
    moved = override(load(), viewer_http="127.0.0.1:7999")
    assert viewer_url(moved) == "http://127.0.0.1:7999/"
    (inst,) = [i for i in moved.instances() if i.service == "viewer"]
    assert inst.argv(moved).count("--http") == 1
    assert (
        viewer_url(override(load(), viewer_http="127.0.0.1:0")) is None
    )  # a free port: see its log
    off = override(load(), viewer_http="off")
    assert "viewer" not in off.services
    assert viewer_url(off) is None


def test_addresses() -> None:
    assert parse_http("0.0.0.0:80") == ("0.0.0.0", 80)
    assert parse_http(":7481") == ("127.0.0.1", 7481)
    assert url_of("0.0.0.0", 80) == "http://127.0.0.1:80/"
    assert http_of_args(["--x", "--http=1.2.3.4:5"]) == "1.2.3.4:5"
    assert http_of_args([]) == "127.0.0.1:7480"
    for bad in ("7480", "host:port", "h:70000"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            parse_http(bad)
