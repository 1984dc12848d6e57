"""The viewer in the default deployment, in a real browser: a new user's path, end to end.

One deployment for the module (``cpt up`` on free ports: router, VT store replicas, world,
tracker, robot agents, viewer), and one unpaced run on it that the tests which only read a
finished run share (``ended_run``); each test makes what it reads, so any one passes alone and in
any order. Then:
- the JSON API and a run's WebSocket stream agree with the tracker's record; a watcher that
  never reads does not hold a run up;
- headless Chromium (Debian's ``chromium``, driven by Playwright, never ``playwright install``)
  loads the page without console errors, sees the robots move during a paced run, and replays a
  finished run with its Track-Outs. Screenshots go to ``out/test-artefacts/viewer/``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from conftest import REPO, ServiceProcess, free_port, missing, start_process

pytestmark = pytest.mark.integration

CHROMIUM = Path("/usr/bin/chromium")
ARTEFACTS = REPO / "out" / "test-artefacts" / "viewer"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TIMEOUT_S = 60.0


@dataclass
class Deployment:
    endpoint: str
    url: str
    up: ServiceProcess
    cwd: Path


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    cwd = tmp_path_factory.mktemp("viewer-up")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    http = f"127.0.0.1:{free_port()}"
    up = start_process(
        "deploy",
        "up",
        "--router",
        endpoint,
        "--viewer-http",
        http,
        "--log-dir",
        str(cwd / "logs"),
        name="cpt up",
        cwd=cwd,
    )
    try:
        up.wait_log("ready", timeout_s=180)
        yield Deployment(endpoint, f"http://{http}/", up, cwd)
    finally:
        with contextlib.suppress(Exception):
            up.terminate(timeout_s=60)
        up.close()


def cpt_run(d: Deployment, name: str, *extra: str) -> subprocess.Popen[bytes]:
    """``cpt run`` against the deployment, as a user types it (returns at once)."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deploy",
            "run",
            "--field",
            "S",
            "--method",
            "cvtf",
            "--seed",
            "5",
            "--name",
            name,
            "--out",
            str(d.cwd / name),
            "--connect",
            d.endpoint,
            "--no-progress",
            *extra,
        ],
        cwd=d.cwd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def finish(proc: subprocess.Popen[bytes], timeout_s: float = 240.0) -> str:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, err.decode()[-2000:]
    return out.decode()


def tracker_has_ended(d: Deployment, run: str) -> None:
    """Block until the deployment's viewer lists ``run`` as ended with its metrics, i.e. the
    tracker has finalised its record (``cpt run`` returns on the run's end, not the tracker's).
    Synchronous, for module fixtures, which run outside the tests' event loops."""
    direct = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback: no proxy
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        with direct.open(d.url + "api/runs", timeout=TIMEOUT_S) as resp:
            rows = json.load(resp)["runs"]
        row = next((r for r in rows if r["run"] == run), None)
        if row is not None and row["status"] == "ended" and row.get("sr") is not None:
            return
        assert time.monotonic() < deadline, f"the tracker did not finalise {run}: {row}"
        time.sleep(0.2)


@pytest.fixture(scope="module")
def ended_run(deployment: Deployment) -> str:
    """An unpaced run (field S, cVTF, seed 5), finished and finalised by the tracker: the run the
    replay, ``cpt view``, ``cpt export`` and paced-run tests read. Its name."""
    finish(cpt_run(deployment, "ended"))
    tracker_has_ended(deployment, "ended-S-cvtf")
    return "ended-S-cvtf"


async def get_json(session: aiohttp.ClientSession, url: str) -> Any:
    async with session.get(url) as resp:
        assert resp.status == 200, await resp.text()
        return await resp.json()


async def until_ended(session: aiohttp.ClientSession, base: str, run: str) -> dict[str, Any]:
    """The run's row in /api/runs once the tracker has finalised it (each ask is bounded)."""
    async with asyncio.timeout(TIMEOUT_S):
        while True:
            rows = (await get_json(session, base + "api/runs"))["runs"]
            row = next((r for r in rows if r["run"] == run), None)
            if row is not None and row["status"] == "ended" and row.get("sr") is not None:
                return dict(row)
            await asyncio.sleep(0.2)


async def test_api_and_stream_agree_with_the_tracker(deployment: Deployment) -> None:
    d, run = deployment, "api-S-cvtf"
    async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=TIMEOUT_S)) as session:
        async with session.get(d.url) as resp:
            assert resp.status == 200
            page = await resp.text()
        assert '<canvas id="arena"' in page
        for name in ("viewer.js", "draw.js", "viewer.css"):
            async with session.get(d.url + "static/" + name) as resp:
                assert resp.status == 200, name
        async with session.get(d.url + "static/..%2Fservice.py") as resp:
            assert resp.status == 404

        # one watcher reads everything, one never reads: neither holds the run up
        live = await session.ws_connect(d.url + f"api/runs/{run}/stream")
        stalled = await session.ws_connect(d.url + f"api/runs/{run}/stream")
        first = json.loads((await live.receive(timeout=TIMEOUT_S)).data)
        assert first == {"type": "waiting", "run": run}
        proc = cpt_run(d, "api")
        seen: list[dict[str, Any]] = []
        async with asyncio.timeout(240):
            while True:
                msg = json.loads((await live.receive()).data)
                seen.append(msg)
                if msg["type"] == "end":
                    break
        finish(proc)
        await stalled.close()
        await live.close()
        kinds = {m["type"] for m in seen}
        assert {"snapshot", "truth", "behaviour", "trackout", "plume", "end"} <= kinds
        assert seen[0]["type"] == "snapshot"
        assert seen[0]["arena"]["method"] == "cvtf"

        row = await until_ended(session, d.url, run)
        record = await get_json(session, d.url + f"api/runs/{run}")
        result = record["result"]
        done = [t for t in result["trackouts"] if t["outcome"] != "cut"]
        wins = sum(1 for t in done if t["outcome"] == "success")
        assert (row["field"], row["method"], row["trackouts"], row["successes"]) == (
            "S",
            "cvtf",
            len(done),
            wins,
        )
        assert row["sr"] == pytest.approx(wins / len(done))
        streamed = [m["trackout"] for m in seen if m["type"] == "trackout"]
        assert len(streamed) == len(result["trackouts"])
        assert seen[-1]["counts"]["trackouts"] == len(done)

        bundle = await get_json(session, d.url + f"api/runs/{run}/replay")
        assert len(bundle["trackouts"]) == len(result["trackouts"])
        assert bundle["ks"] == result["trajectory"]["k"]
        assert bundle["plume"], "the replay carries the plume"
        assert bundle["vts"], "a cVTF run's VTs come from the store"
        assert all(v["q"] is not None for v in bundle["vts"])
    # every message the viewer saw on the run's channels was one it understands
    log = (d.cwd / "logs" / "viewer-0.log").read_text()
    assert '"bad message"' not in log


# -- the browser --------------------------------------------------------------------------------
# Playwright's async API, one Chromium per test: its sync API runs its own event loop on
# greenlets in the test process, which outlives the test and upsets later asyncio tests.


def _need_chromium() -> None:
    if not CHROMIUM.exists():
        missing(f"{CHROMIUM} is missing (apt-get install -y chromium)")


@contextlib.asynccontextmanager
async def chromium() -> AsyncIterator[Any]:
    _need_chromium()
    from playwright.async_api import async_playwright

    profile = Path(tempfile.mkdtemp(prefix="cpt-chromium-"))
    try:
        async with async_playwright() as p:
            ctx = await p.chromium.launch_persistent_context(
                str(profile),
                executable_path=str(CHROMIUM),
                headless=True,
                args=CHROMIUM_ARGS,
                viewport={"width": 1400, "height": 900},
            )
            try:
                yield ctx
            finally:
                await ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


async def _page(browser: Any) -> tuple[Any, list[str]]:
    page = await browser.new_page()
    problems: list[str] = []
    page.on(
        "console",
        lambda m: (
            problems.append(f"{m.type}: {m.text}") if m.type in ("error", "warning") else None
        ),
    )
    page.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
    return page, problems


async def _drawn(page: Any) -> dict[str, list[int]]:
    raw = await page.get_attribute("#arena", "data-drawn")
    assert raw, "the page exposes where it drew the robots"
    return dict(json.loads(raw))


async def test_a_paced_run_moves_on_the_page(deployment: Deployment, ended_run: str) -> None:
    d, run = deployment, "paced-S-cvtf"
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    async with chromium() as browser:
        page, problems = await _page(browser)
        await page.goto(d.url + f"#live/{run}")
        proc = cpt_run(d, "paced", "--pace", "4", "--set", "time_limit_s=40")
        try:
            await page.wait_for_function(
                "Number(document.getElementById('arena').dataset.k) >= 8",
                timeout=TIMEOUT_S * 1000,
            )
            first = await _drawn(page)
            shot1 = await page.locator("#arena").screenshot(path=str(ARTEFACTS / "live-1.png"))
            k1 = int(await page.get_attribute("#arena", "data-k") or 0)
            await page.wait_for_function(
                f"Number(document.getElementById('arena').dataset.k) >= {k1 + 12}",
                timeout=TIMEOUT_S * 1000,
            )
            second = await _drawn(page)
            shot2 = await page.locator("#arena").screenshot(path=str(ARTEFACTS / "live-2.png"))
            await page.screenshot(path=str(ARTEFACTS / "live-page.png"), full_page=True)
            assert first.keys() == second.keys()
            assert first != second, "the robots' drawn positions change during the run"
            assert shot1 != shot2, "the canvas pixels change too"
            assert (await page.locator("#run-meta").inner_text()).endswith("live")
        finally:
            finish(proc)
        assert not problems, problems
    # the pace changed the wall clock only: the Track-Outs completed before its time limit are
    # those the unpaced run of the same seed had by then
    async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=TIMEOUT_S)) as session:
        await until_ended(session, d.url, run)  # cpt run returns before the tracker finalises
        paced = (await get_json(session, d.url + f"api/runs/{run}"))["result"]
        unpaced = (await get_json(session, d.url + f"api/runs/{ended_run}"))["result"]
    limit_k = paced["ended"]["k"]

    def before_limit(rec: dict[str, Any]) -> list[dict[str, Any]]:
        return [
            {k: v for k, v in t.items() if k != "run"}
            for t in rec["trackouts"]
            if t["outcome"] != "cut" and t["k_end"] < limit_k
        ]

    assert before_limit(paced), "the paced run should complete Track-Outs before its limit"
    assert before_limit(paced) == before_limit(unpaced)


async def test_the_replay_of_a_finished_run_shows_its_trackouts(
    deployment: Deployment, ended_run: str
) -> None:
    d, run = deployment, ended_run
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    async with chromium() as browser:
        page, problems = await _page(browser)
        await page.goto(d.url)
        # the list of runs shows it with its metrics; a click starts its replay
        row = page.locator(f"#runs-body tr[data-run='{run}']")
        await row.wait_for(timeout=TIMEOUT_S * 1000)
        await page.wait_for_function(
            f"document.querySelector(\"#runs-body tr[data-run='{run}'] td.state\").textContent === 'ended'",
            timeout=TIMEOUT_S * 1000,
        )
        await row.click()
        await page.wait_for_function(
            "document.getElementById('arena').dataset.mode === 'replay'", timeout=TIMEOUT_S * 1000
        )
        total = await page.evaluate("window.cptViewer.replay().bundle.trackouts.length")
        assert total > 0
        last = await page.evaluate("window.cptViewer.replay().bundle.ks.length - 1")
        await page.evaluate(f"window.cptViewer.showReplayAt({last})")
        await page.wait_for_function(
            f"Number(document.getElementById('arena').dataset.trackouts) === {total}",
            timeout=10_000,
        )
        shown = int(await page.inner_text("#n-to"))
        assert shown == await page.evaluate(
            "window.cptViewer.replay().bundle.trackouts.filter(t => t.outcome !== 'cut').length"
        )
        await page.screenshot(path=str(ARTEFACTS / "replay-end.png"), full_page=True)
        # playing from the middle moves the slider on by itself
        await page.evaluate(f"window.cptViewer.showReplayAt({last // 2})")
        await page.select_option("#speed", "32")
        await page.click("#play")
        await page.wait_for_function(
            f"Number(document.getElementById('slider').value) > {last // 2 + 5}",
            timeout=TIMEOUT_S * 1000,
        )
        await page.click("#play")
        await page.evaluate(f"window.cptViewer.showReplayAt({int(last * 0.6)})")
        await page.screenshot(path=str(ARTEFACTS / "replay-middle.png"), full_page=True)
        assert not problems, problems


async def test_cpt_view_serves_the_page_against_a_running_deployment(
    deployment: Deployment, ended_run: str
) -> None:
    """``cpt view`` serves the same page against a running deployment."""
    d, run = deployment, ended_run
    http = f"127.0.0.1:{free_port()}"
    view = start_process(
        "deploy", "view", "--connect", d.endpoint, "--http", http, name="cpt view", cwd=d.cwd
    )
    try:
        serving = view.wait_log("viewer serving", timeout_s=TIMEOUT_S)
        assert serving["url"] == f"http://{http}/"
        async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=TIMEOUT_S)) as s:
            row = await until_ended(s, f"http://{http}/", run)
        assert row["method"] == "cvtf"
    finally:
        assert view.terminate() == 0
        view.close()


def test_cpt_export_asks_the_tracker_over_the_bus(
    deployment: Deployment, ended_run: str, tmp_path: Path
) -> None:
    """``cpt export`` asks the tracker over the bus for a recorded run and writes it as MCAP."""
    d, run = deployment, ended_run
    out = tmp_path / "run.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "deploy",
            "export",
            run,
            "--mcap",
            str(out),
            "--connect",
            d.endpoint,
        ],
        cwd=d.cwd,
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    from mcap.reader import make_reader

    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    assert {"/arena", "/robots", "/trackouts", "/vts", "/plume", "/wind", "/robot/0/pose"} <= topics
    missing = subprocess.run(
        [
            sys.executable,
            "-m",
            "deploy",
            "export",
            "never-ran",
            "--mcap",
            str(out),
            "--connect",
            d.endpoint,
        ],
        cwd=d.cwd,
        capture_output=True,
        timeout=120,
    )
    assert missing.returncode == 1
    assert b"no ended record" in missing.stderr
