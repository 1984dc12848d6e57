"""The calibration's pure core (services/experiments/calibration.py): the statistics a trial is
judged on, its loss against the paper's printed numbers, and the near-best set."""

from __future__ import annotations

from typing import Any

import pytest

from services.experiments import calibration as cal


def _cell(
    field: str, method: str, succ: list[int], total: list[int], cys: list[Any]
) -> dict[str, Any]:
    return {
        "field": field,
        "method": method,
        "successes_per_run": succ,
        "trackouts_per_run": total,
        "cys_per_run": cys,
    }


def _summary(cvtf_sr: dict[str, tuple[int, int]], cys: dict[str, float]) -> dict[str, Any]:
    cells = []
    for f in cal.FIELDS:
        s, t = cvtf_sr[f]
        cells.append(_cell(f, "cvtf", [s, 0], [t, 0], [cys["cvtf"], None]))
        cells += [_cell(f, m, [1, 1], [2, 2], [cys[m], cys[m]]) for m in ("bus", "rbus")]
    return {"cells": cells}


def test_the_paper_numbers_give_zero_loss() -> None:
    # 5857/10000 etc.: exactly the paper's sr; cys exactly the paper's (VTF's from cVTF's runs)
    sr = {"M": (5857, 10000), "S": (4891, 10000), "N": (5013, 10000)}
    summary = _summary(sr, {"bus": 8.96, "rbus": 8.39, "cvtf": 7.36})
    st = cal.target_stats(summary)
    assert st["sr"] == pytest.approx(cal.TARGET_SR)
    assert st["cys"]["vtf"] == st["cys"]["cvtf"] == pytest.approx(7.36)
    terms = cal.loss_terms(st, wind_share=0.6)
    # only VTF's cys misses: our VTF is cVTF run for run, the paper's VTF 8.02
    assert {k for k, v in terms.items() if v > 1e-9} == {"cys vtf"}
    assert terms["cys vtf"] == pytest.approx(((7.36 - 8.02) / cal.CYS_UNIT) ** 2)


def test_loss_units_and_the_wind_hinge() -> None:
    sr = {"M": (5857 + 500, 10000), "S": (4891, 10000), "N": (5013, 10000)}  # M 5 pt high
    st = cal.target_stats(_summary(sr, {"bus": 8.96, "rbus": 8.39 + 0.5, "cvtf": 8.02}))
    terms = cal.loss_terms(st, wind_share=0.3)
    assert terms["sr M"] == pytest.approx(1.0)
    assert terms["cys rbus"] == pytest.approx(1.0)
    assert terms["wind"] == pytest.approx(4.0)  # 20 pt below the majority, 10 pt a unit
    assert cal.loss_terms(st, wind_share=0.9)["wind"] == 0.0


def test_a_missing_statistic_is_penalised() -> None:
    sr = {"M": (0, 0), "S": (1, 2), "N": (1, 2)}
    st = cal.target_stats(_summary(sr, {"bus": 9.0, "rbus": 9.0, "cvtf": 9.0}))
    assert st["sr"]["M"] is None
    assert cal.loss_terms(st, 0.6)["sr M"] == 9.0


def test_bootstrap_resamples_runs() -> None:
    sr = {"M": (5, 10), "S": (5, 10), "N": (5, 10)}
    summary = _summary(sr, {"bus": 9.0, "rbus": 8.0, "cvtf": 7.0})
    b = cal.bootstrap(summary, 0.6, seed=1, n=50)
    # run 1 of cVTF has no Track-Out, so cVTF's sr is the same on every resampling with run 0;
    # the few that draw run 1 only leave cVTF without sr and cys (3 units each): the sd is theirs
    assert b["loss_sd"] is not None
    assert b["loss_sd"] > 0.0
    assert b["sr_sd"]["M"] == pytest.approx(0.0)
    assert cal.bootstrap(summary, 0.6, seed=1, n=50) == b  # seeded


def test_near_best_spread() -> None:
    def t(n: int, loss: float, sd: float, period: float, air: str) -> dict[str, Any]:
        params = {s.name: 0.0 for s in cal.SPACE} | {"fan_period_s": period, "airflow": air}
        return {"number": n, "loss": loss, "loss_sd": sd, "params": params}

    trials = [
        t(0, 10.0, 1.0, 24.0, "cfd"),
        t(1, 11.5, 3.0, 12.0, "kinematic"),
        t(2, 30.0, 1.0, 48.0, "cfd"),
    ]
    nb = cal.near_best(trials)
    assert nb["best"] == 0
    assert nb["trials"] == [0, 1]
    assert nb["bound"] == pytest.approx(12.0)
    assert nb["spread"]["fan_period_s"] == [12.0, 24.0]
    assert nb["spread"]["airflow"] == ["cfd", "kinematic"]


def test_sets_follow_the_space() -> None:
    params = {"release_rate_hz": 20.0, "airflow": "cfd", "fan_period_s": 24.0}
    assert cal.sets_of(params) == ["airflow=cfd", "fan_period_s=24.0", "release_rate_hz=20.0"]
