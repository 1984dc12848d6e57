"""The in-process runner on the real cores: deterministic, databases as design §3.4 says, records whole."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol.messages import Method, RunRequest
from services.experiments import cli, inproc
from services.experiments.inproc import RunSetupError, database_for

SHORT_S = 90.0  # a short run keeps the suite fast; long enough for several Track-Outs


def _req(method: Method, seed: int = 3, **kw: object) -> RunRequest:
    return RunRequest.model_validate(
        {
            "run": f"t-{method.replace('+', 'p')}",
            "field": "S",
            "method": method,
            "seed": seed,
            "time_limit_s": SHORT_S,
            **kw,
        }
    )


def test_same_seed_gives_the_same_records() -> None:
    a = inproc.run(_req("cvtf"))
    b = inproc.run(_req("cvtf"))
    assert a.trackouts == b.trackouts
    assert a.trajectory == b.trajectory
    assert a.metrics() == b.metrics()
    assert a.ended == b.ended


def test_run_records_are_consistent_with_the_end() -> None:
    res = inproc.run(_req("bus", seed=5))
    assert res.ended.reason in ("timeout", "all_home")
    assert res.ended.k == res.trajectory.k[-1]
    assert res.trajectory.k[0] == 0
    assert set(res.trajectory.xy) == {s.robot for s in res.started.robots}
    for rec in res.trackouts:
        assert rec.k_start <= rec.k_end <= res.ended.k
        assert rec.outcome != "success" or 4 <= rec.t_l <= 18
    # every robot's Track-Out indices are 0..n-1: none lost, none twice
    for robot in {r.robot for r in res.trackouts}:
        idx = [r.index for r in res.trackouts if r.robot == robot]
        assert idx == list(range(len(idx)))


def test_cvtf_shares_one_database_and_vtf_keeps_one_per_robot() -> None:
    shared = inproc.run(_req("cvtf")).started
    private = inproc.run(_req("vtf")).started
    assert shared.vt_db is not None
    assert {database_for(shared, r, True) for r in range(4)} == {shared.vt_db}
    assert len({database_for(private, r, False) for r in range(4)}) == 4


def test_a_bad_parameter_is_refused_before_running() -> None:
    with pytest.raises(RunSetupError, match="lambda"):
        inproc.validate(_req("cvtf", params={"lambda": 2}))
    with pytest.raises(RunSetupError, match="fan_period_s"):
        inproc.validate(_req("cvtf", world={"fan_period_s": -1.0}))


def test_cpt_run_writes_run_json_and_a_trajectory(tmp_path: Path) -> None:
    code = cli.main(
        [
            "run",
            "--field",
            "M",
            "--method",
            "vtf+",
            "--seed",
            "2",
            "--out",
            str(tmp_path),
            "--set",
            f"time_limit_s={SHORT_S}",
            "--set",
            "fan_period_s=12",
            "--transport",
            "inproc",
        ]
    )
    assert code == 0
    data = (tmp_path / "run.json").read_text()
    assert '"fan_period_s": 12' in data
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000


def test_cpt_refuses_an_unknown_setting_with_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli.main(["run", "--out", str(tmp_path), "--set", "lamda=10", "--transport", "inproc"])
    assert code == 2
    assert "unknown parameter 'lamda'" in capsys.readouterr().err
