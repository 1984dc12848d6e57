"""A Track-Out method defined only in the tests (``tests/plugins/cpt_test_methods``, entry point
group ``cpt_vtf.methods``) runs the same campaign in process and over the bus, as real processes
that find it through PYTHONPATH: the same Track-Out records, read for read."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from bus_campaigns import campaign_both, start_services, summary, trackout_rows
from conftest import Router, ServiceProcess

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_a_plugin_method_gives_identical_records_in_process_and_over_the_bus(
    method_plugins: Path,
    router: Router,
    spawn: Callable[..., ServiceProcess],
    tmp_path: Path,
) -> None:
    start_services(spawn, router, tmp_path)
    args = ["--fields", "M", "--methods", "probe", "--runs", "2", "--seed", "40"]
    args += ["--set", "time_limit_s=90", "--no-progress", "--name", "plug"]
    inproc, zenoh = campaign_both(router, tmp_path, args)
    a, b = trackout_rows(inproc), trackout_rows(zenoh)
    assert a
    assert {r["method"] for r in a} == {"probe"}
    # The shared database was read: some Track-Out saw trails another Track-Out stored.
    assert any(int(r["n_nearby"]) > 0 for r in a)
    assert a == b
    assert summary(inproc)["cells"] == summary(zenoh)["cells"]
