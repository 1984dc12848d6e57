"""``--cluster`` (services/experiments/cluster.py) as the commands take it: which wiring it
chooses, what it refuses, what reaches each part of a study, and the task key of a run."""

from __future__ import annotations

import argparse

import pytest

from protocol.messages import RunRequest
from services.experiments import cli, execution
from services.experiments.cluster import task_key
from services.experiments.execution import CommandError, Execution
from services.experiments.study import parts as study


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    cli.register(p.add_subparsers(dest="command", required=True))
    return p


@pytest.mark.parametrize(
    "argv",
    [
        ["campaign", "--out", "x"],
        ["sweep", "--out", "x", "--param", "lambda", "--values", "10,18"],
        ["reproduce", "--out", "x"],
    ],
)
def test_cluster_chooses_the_in_process_cores_and_transport_zenoh_is_refused(
    argv: list[str],
) -> None:
    ex = cli._execution(_parser().parse_args([*argv, "--cluster", "tcp://127.0.0.1:1"]))
    assert ex.cluster == "tcp://127.0.0.1:1"
    assert ex.transport == "inproc"
    ex = cli._execution(
        _parser().parse_args([*argv, "--cluster", "local", "--transport", "inproc"])
    )
    assert (ex.cluster, ex.transport) == ("local", "inproc")
    with pytest.raises(CommandError, match="--cluster"):
        cli._execution(_parser().parse_args([*argv, "--cluster", "local", "--transport", "zenoh"]))
    plain = cli._execution(_parser().parse_args(argv))
    assert plain.cluster is None
    assert plain.transport == cli.DEFAULT_TRANSPORT


def test_a_refused_combination_is_one_line_and_exit_code_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = cli.main(["campaign", "--out", "x", "--cluster", "local", "--transport", "zenoh"])
    assert code == 2
    assert "--cluster runs the in-process cores" in capsys.readouterr().err


def test_study_hands_the_cluster_to_every_part() -> None:
    args = _parser().parse_args(["study", "--out", "x", "--cluster", "local"])
    assert args.cluster == "local"
    assert cli._transport(args, "inproc") == "inproc"
    part = study.select("apex")[0]
    assert study.part_execution(part, 1, cluster="local").cluster == "local"
    assert study.part_execution(part, 1).cluster is None


def test_where_the_runs_run_is_recorded_but_does_not_rename_the_campaign() -> None:
    on = Execution(transport="inproc", cluster="tcp://10.0.0.5:8786")
    off = Execution(transport="inproc")
    assert execution._config(on, "campaign")["cluster"] == "tcp://10.0.0.5:8786"
    assert "cluster" not in execution._config(off, "campaign")
    assert execution._name(on, execution._config(on, "campaign")) == execution._name(
        off, execution._config(off, "campaign")
    )


def test_a_task_key_is_the_runs_identity() -> None:
    req = RunRequest(run="c1-S-cvtf-000", field="S", method="cvtf", seed=3)
    same = RunRequest(run="c1-S-cvtf-000", field="S", method="cvtf", seed=3)
    other = req.model_copy(update={"seed": 4})
    assert task_key([req]) == task_key([same])
    assert task_key([req]).startswith("cpt-run-c1-S-cvtf-000-")
    assert task_key([req]) != task_key([other])  # same id, another request: another task
    assert task_key([req, other]) != task_key([req])
