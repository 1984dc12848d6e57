"""A raw zenoh-python flood of wrong-cycle commands against a secured world (docs/deploy.md,
"The 0xbc sample"): does any sample arrive other than as it was sent?

    .venv/bin/python bench/cmd_flood.py --n 400000 --variant same:defaults:block \\
        --variant rand:defaults:block --variant rand:ours:block+express --variant rand:defaults:drop

Starts a secured one-machine deployment (``cpt security init`` with agents robots0-1 and
robots2-3; router, world, agents, tracker) on a free port and a BUS run of it, then for each
``--variant`` (``PAYLOADS:CONFIG:OPTIONS``) opens a raw Zenoh client with agent robots2-3's
credentials and publishes ``--n`` commands of robot 3 at cycle 10**7 (wrong in every run) on
``robot/3/cmd``:

- PAYLOADS ``same`` (one payload), ``k`` (the cycle counts down), ``rand`` (random speeds:
  float64 bytes of every value, 0xbc among them);
- CONFIG ``defaults`` (Zenoh's own transport settings, as a raw client has) or ``ours``
  (the project's session settings: services/runtime/settings.py);
- OPTIONS ``block`` (blocking congestion control, else drop), ``express``.

A second raw client (the ``ros2`` role, which may read commands) subscribes to the key and
compares every payload it receives with the set sent. Prints one JSON line per variant (sent,
seconds, received, different, the first different ones in hex), then the world's refusal lines.
"""

from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from deploy.security.init import init, parse_hosts  # noqa: E402
from protocol.keys import Keys  # noqa: E402
from services.runtime import SessionSettings  # noqa: E402
from services.runtime.bus import zenoh_config  # noqa: E402
from services.runtime.credentials import session_fields  # noqa: E402

FAR_K = 10_000_000
OURS_ONLY = ("max_message_size", "buffer_size", "batch_size")


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def raw_config(sec: Path, role: str, ours: bool) -> zenoh.Config:
    st = SessionSettings.model_validate(session_fields(sec, role, None))
    if ours:
        return zenoh_config(st)
    c = zenoh.Config()  # Zenoh's defaults but for the endpoints and the credentials
    for path, value in st.zenoh_pairs():
        if not any(x in path for x in OURS_ONLY):
            c.insert_json5(path, json.dumps(value))
    return c


def payloads(run: str, kind: str, n: int, rng: random.Random) -> list[bytes]:
    def cmd(k: int, v: float = 0.0, w: float = 0.0) -> bytes:
        out: bytes = msgpack.packb({"kind": "cmd", "v": 1, "run": run, "robot": 3, "k": k,
                                    "v_m_s": v, "omega_rad_s": w})  # fmt: skip
        return out

    if kind == "same":
        return [cmd(FAR_K)] * n
    if kind == "k":
        return [cmd(FAR_K - i) for i in range(n)]
    return [cmd(FAR_K - i, rng.uniform(-1, 1), rng.uniform(-50, 50)) for i in range(n)]


def flood(
    sec: Path, key: str, run: str, variant: str, n: int, chk: zenoh.Session
) -> dict[str, Any]:
    kind, conf, opts = variant.split(":")
    sent = set(payloads(run, kind, n, random.Random(7)))
    sequence = payloads(run, kind, n, random.Random(7))
    got: dict[str, Any] = {"n": 0, "bad": 0, "examples": []}

    def on_sample(s: zenoh.Sample) -> None:  # a Zenoh thread: count and compare only
        b = s.payload.to_bytes()
        got["n"] += 1
        if b not in sent:
            got["bad"] += 1
            if len(got["examples"]) < 5:
                got["examples"].append(b[:80].hex())

    sub: Any = chk.declare_subscriber(key, on_sample)
    att: Any = zenoh.open(raw_config(sec, "agent-robots2-3", conf == "ours"))
    time.sleep(1.0)  # the subscriber reaches the router
    cc = zenoh.CongestionControl.BLOCK if "block" in opts else zenoh.CongestionControl.DROP
    pub: Any = att.declare_publisher(key, express="express" in opts, congestion_control=cc)
    t0 = time.perf_counter()
    for p in sequence:
        pub.put(p)
    secs = time.perf_counter() - t0
    time.sleep(4.0)  # what is in flight arrives
    pub.undeclare()
    att.close()
    sub.undeclare()
    return {"variant": variant, "sent": n, "secs": round(secs, 2),
            "distinct_with_0xbc": sum(1 for x in sent if 0xBC in x),
            "received": got["n"], "different": got["bad"], "examples": got["examples"]}  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--n", type=int, default=400_000, help="commands per variant")
    p.add_argument("--variant", action="append", default=None, help="PAYLOADS:CONFIG:OPTIONS")
    args = p.parse_args()
    variants = args.variant or ["same:defaults:block", "rand:defaults:block"]
    with tempfile.TemporaryDirectory(prefix="cmd-flood-") as tmp:
        work = Path(tmp)
        sec = work / "secure"
        sec.mkdir()
        port = free_port()
        init(sec, parse_hosts(["localhost=127.0.0.1"]), router=f"tls/127.0.0.1:{port}",
             fleet={"robots0-1": (0, 1), "robots2-3": (2, 3)})  # fmt: skip
        up = subprocess.Popen(
            [sys.executable, "-m", "deploy", "up", "-f", str(sec / "deployment.toml"),
             "--only", "router,world_sim,robot_agent,tracker", "--viewer-http", "off",
             "--log-dir", str(work / "logs")],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=REPO,
        )  # fmt: skip
        assert up.stdout is not None
        for raw in iter(up.stdout.readline, b""):
            if b"ready" in raw:
                break
        out = up.stdout
        threading.Thread(
            target=lambda: [None for _ in iter(out.readline, b"")], daemon=True
        ).start()
        with (work / "run.log").open("wb") as log:
            run = subprocess.Popen(
                [sys.executable, "-m", "deploy", "run", "--field", "S", "--method", "bus",
                 "--seed", "5", "--set", "time_limit_s=3000", "--security", str(sec),
                 "--role", "operator", "--no-progress", "--out", str(work / "run")],
                stdout=log, stderr=subprocess.STDOUT, cwd=REPO,
            )  # fmt: skip
        zenoh.init_log_from_env_or("error")
        chk: Any = zenoh.open(raw_config(sec, "ros2", False))
        keys = Keys()
        ann = chk.declare_subscriber(keys.run_announce("*"))
        run_id = str(msgpack.unpackb(ann.recv().payload.to_bytes())["run"])
        key = keys.cmd(run_id, 3)
        try:
            for v in variants:
                print(json.dumps(flood(sec, key, run_id, v, args.n, chk)), flush=True)
        finally:
            chk.close()
            run.terminate()
            run.wait(30)
            up.terminate()
            up.wait(60)
        for ln in (work / "logs" / "world_sim-sim0.log").read_text().splitlines():
            if '"rejected"' not in ln:
                continue  # not a refusal (or not a JSON line: a child's stray output)
            rec = json.loads(ln)
            if rec.get("msg") == "rejected":
                print("world refused:", rec.get("reason"), "count", rec.get("count"),
                      "events", rec.get("events"), str(rec.get("detail"))[:120])  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
