"""The viewer process answers its own names only (issue 24, DNS rebinding): a foreign Host gets
421, a foreign Origin 403 (the page, the API and the WebSocket alike), a name the deployment
allows needs its token."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import aiohttp
import pytest
from conftest import Router, ServiceProcess, free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


async def _status(url: str, **headers: str) -> int:
    async with aiohttp.ClientSession() as s, s.get(url, headers=headers) as r:
        return r.status


def _viewer(spawn: Callable[..., ServiceProcess], router: Router, *extra: str) -> str:
    port = free_port()
    spawn(
        "services.viewer", "--connect", router.endpoint, "--http", f"127.0.0.1:{port}", *extra,
        name="viewer",
    )  # fmt: skip
    return f"http://127.0.0.1:{port}"


async def test_a_foreign_host_or_origin_is_refused(
    spawn: Callable[..., ServiceProcess], router: Router
) -> None:
    base = _viewer(spawn, router)
    port = base.rsplit(":", 1)[1]
    assert await _status(base + "/") == 200
    assert await _status(base + "/", Host=f"localhost:{port}") == 200
    for path in ("/", "/api/runs", "/static/viewer.js", "/api/runs/x/stream"):
        assert await _status(base + path, Host=f"evil.example:{port}") == 421, path
        assert await _status(base + path, Origin="http://evil.example") == 403, path
    assert await _status(base + "/", Origin=f"http://127.0.0.1:{port}") == 200
    async with aiohttp.ClientSession() as s:
        with pytest.raises(aiohttp.WSServerHandshakeError) as err:
            await s.ws_connect(base + "/api/runs/x/stream", origin="http://evil.example")
        assert err.value.status == 403


async def test_an_allowed_name_needs_the_token(
    spawn: Callable[..., ServiceProcess], router: Router, tmp_path: Path
) -> None:
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    base = _viewer(spawn, router, "--allow-host", "lab.example", "--token-file", str(token))
    assert await _status(base + "/", Host="lab.example") == 403
    assert await _status(base + "/?token=wrong", Host="lab.example") == 403
    async with aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as s:
        async with s.get(base + "/?token=s3cret", headers={"Host": "lab.example"}) as r:
            assert r.status == 200
        async with s.get(base + "/api/runs", headers={"Host": "lab.example"}) as r:
            assert r.status == 200  # the cookie it was handed
    assert await _status(base + "/") == 200  # loopback needs none


def test_allowing_a_name_without_a_token_is_refused(
    spawn: Callable[..., ServiceProcess], router: Router
) -> None:
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "services.viewer", "--connect", router.endpoint,
         "--allow-host", "lab.example", "--http", f"127.0.0.1:{free_port()}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2
    assert "no token" in out.stderr
