"""The viewer's HTTP side (aiohttp): the page, its static files, the JSON API, the streams.

Routes (docs/viewer.md):
- ``GET /``: the page; ``GET /static/<file>``: its JavaScript and CSS (package data, no CDN);
- ``GET /api/runs``: every run the tracker knows (field, method, state, sr, counts), live ones
  first, plus the runs the viewer is watching live;
- ``GET /api/runs/<run>``: the tracker's record of the run (``tracker/run/<run>``);
- ``GET /api/runs/<run>/replay``: the replay bundle of an ended run (``replay.py``);
- ``GET /api/runs/<run>/stream`` (WebSocket): a snapshot of the live run, then its updates.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Awaitable, Callable
from importlib import resources
from typing import Any

from aiohttp import WSMsgType, web

from protocol.errors import ProtocolError
from protocol.keys import check_id
from services.viewer.guard import TOKEN_COOKIE, Guard
from services.viewer.service import TrackerUnavailable, Viewer

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]
_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".png": "image/png"}
VIEWER_KEY: web.AppKey[Viewer] = web.AppKey("viewer", Viewer)
GUARD_KEY: web.AppKey[Guard] = web.AppKey("guard", Guard)


@web.middleware
async def check_host(request: web.Request, handler: Handler) -> web.StreamResponse:
    """Host and Origin checked before any route (services/viewer/guard.py)."""
    verdict = request.app[GUARD_KEY].check(
        request.headers.get("Host"),
        request.headers.get("Origin"),
        request.query.get("token"),
        request.cookies.get(TOKEN_COOKIE),
    )
    if verdict.status != 200:
        return web.Response(status=verdict.status, text=verdict.reason + "\n")
    response = await handler(request)
    if verdict.set_cookie and isinstance(response, web.Response):
        response.set_cookie(TOKEN_COOKIE, request.query["token"], httponly=True, samesite="Strict")
    return response


def _static(name: str) -> tuple[bytes, str] | None:
    """A file of the package's ``static/`` directory, by plain name only (no paths)."""
    if "/" in name or "\\" in name or name.startswith("."):
        return None
    suffix = name[name.rfind(".") :] if "." in name else ""
    if suffix not in _TYPES:
        return None
    path = resources.files("services.viewer").joinpath("static", name)
    if not path.is_file():
        return None
    return path.read_bytes(), _TYPES[suffix]


def _json(data: Any, status: int = 200) -> web.Response:
    return web.Response(
        text=json.dumps(data, separators=(",", ":")), status=status, content_type="application/json"
    )


def _run_of(request: web.Request) -> str:
    try:
        return check_id(request.match_info["run"], "run")
    except ProtocolError as exc:
        raise web.HTTPBadRequest(text=exc.reason) from None


async def index(request: web.Request) -> web.StreamResponse:
    found = _static("index.html")
    assert found is not None, "services/viewer/static/index.html is missing from the package"
    return web.Response(body=found[0], content_type="text/html", charset="utf-8")


async def static(request: web.Request) -> web.StreamResponse:
    found = _static(request.match_info["name"])
    if found is None:
        raise web.HTTPNotFound()
    body, ctype = found
    return web.Response(body=body, content_type=ctype, headers={"Cache-Control": "no-cache"})


async def runs(request: web.Request) -> web.StreamResponse:
    viewer = request.app[VIEWER_KEY]
    try:
        listed = await viewer.runs()
    except TrackerUnavailable as exc:
        return _json({"runs": [], "live": viewer.live(), "error": str(exc)})
    # Live runs first, then those under way, then the ended ones (by name, last first: the
    # tracker keeps no start times, and run names carry their campaign and seed).
    rank = {"running": 1, "ended": 2}
    ordered = sorted(listed, key=lambda r: r["run"], reverse=True)
    ordered.sort(key=lambda r: 0 if r.get("live") else rank.get(str(r["status"]), 3))
    return _json({"runs": ordered, "live": viewer.live()})


async def run_record(request: web.Request) -> web.StreamResponse:
    run = _run_of(request)
    try:
        return _json(await request.app[VIEWER_KEY].record(run))
    except TrackerUnavailable as exc:
        return _json({"run": run, "error": str(exc)}, status=503)


async def replay(request: web.Request) -> web.StreamResponse:
    run = _run_of(request)
    try:
        bundle = await request.app[VIEWER_KEY].replay(run)
    except TrackerUnavailable as exc:
        return _json({"run": run, "error": str(exc)}, status=503)
    if bundle is None:
        return _json({"run": run, "error": f"the tracker has no ended record of run {run}"}, 404)
    return _json(bundle)


async def stream(request: web.Request) -> web.StreamResponse:
    run = _run_of(request)
    viewer = request.app[VIEWER_KEY]
    ws = web.WebSocketResponse(heartbeat=20.0)
    await ws.prepare(request)
    q = viewer.watch(run)

    async def send() -> None:
        while True:
            await ws.send_str(await q.next())

    sender = asyncio.create_task(send())
    try:
        async for msg in ws:  # the page sends nothing; this notices when it goes away
            if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                break
    finally:
        viewer.unwatch(run, q)
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, EOFError, ConnectionError):
            await sender
    return ws


def app_for(viewer: Viewer, guard: Guard | None = None) -> web.Application:
    app = web.Application(middlewares=[check_host])
    app[VIEWER_KEY] = viewer
    app[GUARD_KEY] = guard or Guard()
    app.router.add_get("/", index)
    app.router.add_get("/static/{name}", static)
    app.router.add_get("/api/runs", runs)
    app.router.add_get("/api/runs/{run}", run_record)
    app.router.add_get("/api/runs/{run}/replay", replay)
    app.router.add_get("/api/runs/{run}/stream", stream)
    return app


async def serve(viewer: Viewer, host: str, port: int, guard: Guard | None = None) -> web.AppRunner:
    """Start serving; the caller cleans the runner up (``await runner.cleanup()``)."""
    runner = web.AppRunner(app_for(viewer, guard), access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    return runner


def bound_port(runner: web.AppRunner) -> int:
    """The port actually bound (useful with port 0)."""
    for addr in runner.addresses:
        if isinstance(addr, tuple) and len(addr) >= 2:
            return int(addr[1])
    raise RuntimeError("the viewer is not listening")
