"""A policy (a callable obs -> action, named by import path in the run parameters) runs as the
``policy`` and ``cpolicy`` Track-Out methods in ``cpt campaign``, in process and over the bus
(the robot agent a process of its own that loads the policy itself): the same records."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from bus_campaigns import campaign_both, start_services, summary, trackout_rows
from conftest import Router, ServiceProcess

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_a_policy_gives_identical_records_in_process_and_over_the_bus(
    method_plugins: Path,
    router: Router,
    spawn: Callable[..., ServiceProcess],
    tmp_path: Path,
) -> None:
    start_services(spawn, router, tmp_path)
    args = ["--fields", "S", "--methods", "policy,cpolicy", "--runs", "1", "--seed", "40"]
    args += ["--set", "time_limit_s=120", "--no-progress", "--name", "pol"]
    args += ["--set", "policy=cpt_test_methods.policies:choose"]
    inproc, zenoh = campaign_both(router, tmp_path, args)
    a, b = trackout_rows(inproc), trackout_rows(zenoh)
    assert {r["method"] for r in a} == {"policy", "cpolicy"}
    # The policy chose more than one bias, and cpolicy's observations saw the shared trails.
    assert len({r["bias_deg"] for r in a if r["method"] == "policy"}) > 1
    assert any(int(r["n_nearby"]) > 0 for r in a if r["method"] == "cpolicy")
    assert a == b
    assert summary(inproc)["cells"] == summary(zenoh)["cells"]
