"""Fleet memory over the bus (design §6.2): a sequence of runs keeps its VT databases in the
replicated store, gives the same cells as in process, and survives a replica killed between runs.

Every service is a real process on loopback (router, VT store replica, world simulator, robot
agents, tracker). The learners are the plug-in methods vtf-ctx (private databases, which a
sequence keeps in the replicated store too) and cvtf-ctx (the run's shared one).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from bus_campaigns import campaign_both, start_services, summary
from conftest import Router, ServiceProcess

from protocol.messages import RunRequest
from services.experiments import inproc
from services.experiments.bus_runner import bus_transport

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(600)]


def _replica(spawn: Callable[..., ServiceProcess], router: Router, data: Path) -> ServiceProcess:
    return spawn(
        "services.vt_store",
        "--replica-id",
        "r0",
        "--connect",
        router.endpoint,
        "--data",
        str(data),
        "--digest-interval-s",
        "0.1",
        name="vt_store r0",
    )


def test_a_sequence_campaign_gives_the_same_cells_in_process_and_over_the_bus(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    _replica(spawn, router, tmp_path / "vt.sqlite")
    start_services(spawn, router, tmp_path, replica=False)
    args = ["--fields", "S", "--methods", "cvtf-ctx,vtf-ctx", "--runs", "3", "--sequence", "3"]
    args += ["--seed", "5100", "--set", "time_limit_s=60", "--no-progress", "--name", "fleet"]
    inproc, zenoh = campaign_both(router, tmp_path, args)
    a, b = summary(inproc), summary(zenoh)
    assert a["cells"] == b["cells"]
    for cell in a["cells"]:
        curve = cell["sr_by_index"]
        assert [p["index"] for p in curve] == [0, 1, 2]
    # The memory was used: the later runs of cvtf-ctx decided from VTs of earlier ones.
    shared = next(c for c in a["cells"] if c["method"] == "cvtf-ctx")
    assert shared["greedy_share"] > 0.5


def test_the_sequence_database_survives_a_replica_killed_between_runs(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    data = tmp_path / "vt.sqlite"
    replica = _replica(spawn, router, data)
    start_services(spawn, router, tmp_path, replica=False)
    requests = [
        RunRequest(
            run=f"kill-{i}",
            field="S",
            method="cvtf-ctx",
            seed=5200 + i,
            time_limit_s=60.0,
            memory="memkill",
            memory_index=i,
        )
        for i in range(2)
    ]
    reference = inproc.run_sequence(requests)
    assert any(t.stored for t in reference[0].trackouts), "run 0 leaves VTs for run 1"
    assert reference[1].trackouts[0].branch != "random", "run 1 starts from run 0's VTs"
    results = []
    with bus_transport(connect=router.endpoint) as runner:
        results.append(runner.run_one(requests[0]))
        replica.kill()  # SIGKILL: no shutdown, only what it persisted before acknowledging
        replica = _replica(spawn, router, data)  # the same file: the database comes back
        results.append(runner.run_one(requests[1]))
    for got, want in zip(results, reference, strict=True):
        assert got.trackouts == want.trackouts
        assert got.ended.reason == want.ended.reason
