"""A secured deployment across two lab hosts (issue 12, item 3 and defects 2-3).

Host A runs ``cpt up -f DIR/deployment.toml`` (router on tls/0.0.0.0:7447: the lab's namespaces
are private, so 7447 collides with nobody); host B is another machine on the network, from which
``deploy.security.probe`` tries anonymous, wrong-password and certificate-less sessions and
what each role may and may not do. On A, commands without credentials say "refused".
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from deploy.lab import Lab
from deploy.security.init import init, parse_hosts

from .conftest import Lines

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_secured_deployment_refuses_strangers_and_keeps_roles_to_their_keys(
    lab_factory: Callable[..., Lab], tmp_path: Path
) -> None:
    lab = lab_factory(2)
    a, b = lab.hosts
    sec = tmp_path / "secure"
    init(sec, parse_hosts([f"A={a.addr}", f"B={b.addr}"]))  # router tls/127.0.0.1:7447
    up = a.python(
        "deploy", "up", "-f", str(sec / "deployment.toml"), "--router-listen", "tls/0.0.0.0:7447",
        "--log-dir", str(tmp_path / "logs"), stdout=subprocess.PIPE, cwd=tmp_path,
    )  # fmt: skip
    Lines(up).wait("ready:", timeout_s=120)

    # From host B, over the lab's network, with B's own certificate.
    done = b.run(
        sys.executable, "-m", "deploy.security.probe", "--security", str(sec),
        "--router", f"tls/{a.addr}:7447", timeout_s=120,
    )  # fmt: skip
    report = json.loads(done.stdout)
    wrong = [x for x in report["attempts"] if not x["ok"]]
    assert wrong == [], wrong
    assert report["refused"] >= 9  # 5 sessions, 4 role actions: none got through

    # A real run over the secured bus, from B: the operator may, the observer may not.
    common = ["--field", "S", "--method", "cvtf", "--set", "time_limit_s=10", "--no-progress",
              "--security", str(sec), "--host", "B", "--connect", f"tls/{a.addr}:7447"]  # fmt: skip
    op = b.run(sys.executable, "-m", "deploy", "run", *common, "--role", "operator",
               "--out", str(tmp_path / "op"), timeout_s=180)  # fmt: skip
    assert op.returncode == 0, op.stderr[-2000:]
    assert (tmp_path / "op" / "run.json").exists()
    obs = b.run(sys.executable, "-m", "deploy", "run", *common, "--name", "obs",
                "--out", str(tmp_path / "obs"), timeout_s=180)  # fmt: skip
    assert obs.returncode != 0
    assert "no world simulator answers" in obs.stderr + obs.stdout
    # cpt study takes the same options: one small part (4 runs) over the secured bus.
    study = b.run(sys.executable, "-m", "deploy", "study", "--only", "apex", "--runs", "1",
                  "--sweep-runs", "1", "--deciding-runs", "1", "--transport", "zenoh",
                  *common[6:], "--role", "operator", "--out", str(tmp_path / "study"),
                  timeout_s=300)  # fmt: skip
    assert study.returncode == 0, study.stderr[-2000:]
    assert (tmp_path / "study" / "apex" / "summary.json").exists()

    # On A, without credentials: refused, with the way out; never a missing router.
    status = a.run(sys.executable, "-m", "deploy", "status", "--connect", "tls/127.0.0.1:7447")
    assert status.returncode == 1
    assert "refused" in status.stderr
    assert "--security" in status.stderr
    assert "is a router running" not in status.stderr
    ok = a.run(sys.executable, "-m", "deploy", "status", "--security", str(sec))
    assert ok.returncode == 0, ok.stderr
    assert "world_sim" in ok.stdout

    out = tmp_path / "run"
    run = a.run(
        sys.executable, "-m", "deploy", "run", "--field", "S", "--method", "bus",
        "--set", "time_limit_s=5", "--out", str(out), "--no-progress", timeout_s=120,
    )  # fmt: skip
    assert run.returncode != 0
    assert "refused" in run.stderr + run.stdout
    assert not (Path(a.run("pwd").stdout.strip()) / ".cpt" / "logs" / "embedded").exists()
    assert not (out / "run.json").exists()
