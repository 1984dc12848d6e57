"""What a secured deployment lets through: a list of attempts, each expected allowed or refused.

    python -m deploy.security.probe --security DIR [--router EP]   # prints one JSON object

Run it from any machine that reaches the router (the lab runs it from another host). Sessions
that must not open: anonymous (plain TCP, TLS without a certificate or user), a wrong password,
a right password without a certificate. Then, with the roles' own credentials: the observer
reads liveliness, store stats and tracker queries but cannot write to the store or start a run;
a robot cannot answer ``run/*/start`` nor publish truth frames. Each attempt has a control (the
same thing done by the role that may) so that a refusal cannot be an empty system. The output
is ``{"attempts": [{"name", "expected", "outcome", "ok"}...], "tried", "refused", "as_expected"}``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from protocol.codec import decode, encode
from protocol.errors import ProtocolError
from protocol.messages import ErrorReply
from protocol.vt import VtAck, VtStats, VtWrite
from services.runtime import Bus, SessionSettings
from services.runtime.credentials import load_index, session_fields
from services.runtime.endpoints import parse_endpoint

PROBE_DB = "security-probe"
WAIT_S = 2.0


def _settings(
    directory: Path, role: str | None, router: str | None, **change: Any
) -> SessionSettings:
    fields = session_fields(directory, role or "observer", None)
    if router:
        fields["connect"] = (router,)
    if role is None:
        fields["auth"] = {}
    for path, value in change.items():
        head, _, tail = path.partition("__")
        if tail:
            fields[head] = {**fields[head], tail: value}
        else:
            fields[head] = value
    return SessionSettings.model_validate(fields)


async def _opens(s: SessionSettings) -> bool:
    try:
        async with Bus(s):
            return True
    except ConnectionError:
        return False


async def probe(directory: Path, router: str | None = None) -> dict[str, Any]:
    d = directory
    index_router = router or session_fields(d, "observer", None)["connect"][0]
    parsed = parse_endpoint(index_router)
    plain = str(parsed.with_proto("tcp")) if parsed is not None else index_router
    attempts: list[dict[str, Any]] = []

    def note(name: str, expected: str, outcome: str) -> None:
        attempts.append(
            {"name": name, "expected": expected, "outcome": outcome, "ok": expected == outcome}
        )

    async def session(name: str, expected: str, s: SessionSettings) -> None:
        note(name, expected, "opened" if await _opens(s) else "refused")

    await session(
        "anonymous, plain TCP", "refused",
        SessionSettings(mode="client", connect=(plain,), listen=()),
    )  # fmt: skip
    await session(
        "anonymous, TLS without certificate or user", "refused",
        _settings(d, None, router, tls__connect_certificate=None, tls__connect_private_key=None),
    )  # fmt: skip
    await session("certificate, no user", "refused", _settings(d, None, router))
    await session(
        "certificate, wrong password", "refused",
        _settings(d, "observer", router, auth={"user": "observer", "password": "wrong"}),
    )  # fmt: skip
    await session(
        "right password, no certificate", "refused",
        _settings(d, "observer", router, tls__connect_certificate=None, tls__connect_private_key=None),
    )  # fmt: skip
    await session("observer credentials", "opened", _settings(d, "observer", router))

    def s(role: str) -> SessionSettings:
        return _settings(d, role, router)

    async with (
        Bus(s("observer")) as obs,
        Bus(s(_an_agent(d))) as robot,
        Bus(s("world")) as world,
        Bus(s("operator")) as op,
    ):
        k = obs.keys
        alive = await obs.alive(k.alive_all(), timeout_s=WAIT_S)
        note("observer: liveliness (cpt status)", "allowed", "allowed" if alive else "refused")

        write = VtWrite(db=PROBE_DB, k=0, actor="probe", seq=1)
        robot_acks = await _replies(robot, k.vt_write(PROBE_DB), encode(write), VtAck)
        note("robot: VT store write (control)", "allowed", "allowed" if robot_acks else "refused")
        before = await _replies(obs, k.vt_stats(PROBE_DB), None, VtStats)
        note("observer: store stats", "allowed", "allowed" if before else "refused")
        forged = VtWrite(db=PROBE_DB, k=0, actor="probe", seq=2)
        obs_acks = await _replies(obs, k.vt_write(PROBE_DB), encode(forged), VtAck)
        await obs.publish(k.vt_ops(PROBE_DB, "probe"), encode(forged))
        after = await _replies(obs, k.vt_stats(PROBE_DB), None, VtStats)
        digests = {m.replica: m.digest for m in before}
        changed = bool(obs_acks) or {m.replica: m.digest for m in after} != digests
        note("observer: VT store write", "refused", "allowed" if changed else "refused")

        tracker = await obs.query(k.tracker_runs(), timeout_s=WAIT_S)
        note(
            "observer: tracker query",
            "allowed",
            "allowed" if any(r.ok for r in tracker) else "refused",
        )

        # A start query with an undecodable payload: the world refuses the request itself
        # (bad_request) without starting anything, which proves the query reached it.
        op_start = await op.query(k.run_start("probe"), payload=b"x", timeout_s=WAIT_S)
        note("operator: run/*/start reaches the world (control)", "allowed",
             "allowed" if _errors(op_start) else "refused")  # fmt: skip
        obs_start = await obs.query(k.run_start("probe"), payload=b"x", timeout_s=WAIT_S)
        note("observer: start a run", "refused", "allowed" if _errors(obs_start) else "refused")

        async def fake_world(q: Any) -> None:
            q.reply(q.key, b"robot answered")

        async with robot.queryable(k.run_start("*"), fake_world):
            await asyncio.sleep(0.5)  # let a declaration that got through propagate
            replies = await op.query(k.run_start("probe"), payload=b"x", timeout_s=WAIT_S)
        robot_answered = any(r.ok and r.payload == b"robot answered" for r in replies)
        note("robot: answer run/*/start", "refused", "allowed" if robot_answered else "refused")

        truth_key = k.truth("probe")
        got: list[bytes] = []
        async with obs.subscribe(k.truth("*")) as sub:
            await world.wait_subscribers(truth_key, timeout_s=WAIT_S)
            await robot.publish(truth_key, b"forged by a robot")
            await world.publish(truth_key, b"from the world")
            await _collect(sub.get, got)
        note("world: truth frame (control)", "allowed", "allowed" if b"from the world" in got else "refused")  # fmt: skip
        note("robot: publish a truth frame", "refused",
             "allowed" if b"forged by a robot" in got else "refused")  # fmt: skip

    refused = [a for a in attempts if a["outcome"] == "refused"]
    return {
        "attempts": attempts,
        "tried": len(attempts),
        "refused": len(refused),
        "as_expected": sum(a["ok"] for a in attempts),
    }


def _an_agent(directory: Path) -> str:
    """A robot-agent process's user (agent-<id>: one per process, deploy/security/policy.py)."""
    found = sorted((directory / load_index(directory)["credentials"]).glob("agent-*.password"))
    if not found:
        raise SystemExit(f"{directory} has no robot-agent user (agent-*.password)")
    return str(found[0].stem)


async def _replies(bus: Bus, key: str, payload: bytes | None, kind: type[Any]) -> list[Any]:
    replies = await bus.query(key, payload=payload, timeout_s=WAIT_S)
    return [decode(r.payload, [kind]) for r in replies if r.ok]


def _errors(replies: list[Any]) -> list[ErrorReply]:
    out = []
    for r in replies:
        if not r.ok and not r.is_timeout:
            with contextlib.suppress(ProtocolError):
                out.append(decode(r.payload, [ErrorReply]))
    return out


async def _collect(get: Callable[..., Awaitable[Any]], into: list[bytes]) -> None:
    try:
        while len(into) < 2:
            into.append((await get(timeout_s=WAIT_S)).payload)
    except TimeoutError:
        pass  # the forged one never comes: what we wanted to see


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.security.probe", description=__doc__)
    p.add_argument("--security", type=Path, required=True, metavar="DIR")
    p.add_argument("--router", default=None, help="router endpoint (default from DIR)")
    args = p.parse_args(argv)
    out = asyncio.run(probe(args.security, args.router))
    print(json.dumps(out))
    return 0 if out["as_expected"] == out["tried"] else 1


if __name__ == "__main__":
    sys.exit(main())
