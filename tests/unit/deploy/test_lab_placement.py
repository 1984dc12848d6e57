"""The secured lab placement's files (deploy/lab/placement.py, ``secured_files``): each host runs
only its own services, each as its own role, on the TLS router, and the router's access control
knows both agent processes. Made without a lab: only the files (the lab's hosts' addresses are
fixed, deploy/lab/hosts.py)."""

from __future__ import annotations

import json
from pathlib import Path

from deploy.deployment import load
from deploy.lab.hosts import Lab
from deploy.lab.placement import FLEET, secured_files


def test_each_host_runs_its_own_services_as_their_own_roles(tmp_path: Path) -> None:
    lab = Lab(4)  # not created: its hosts' names and addresses only
    sec, files = secured_files(lab, tmp_path)
    a = lab.hosts[0]
    deps = {name: load(path) for name, path in files.items()}
    assert {n: sorted(d.services) for n, d in deps.items()} == {
        "A": ["router", "tracker", "vt_store", "world_sim"],
        "B": ["robot_agent"],
        "C": ["robot_agent"],
        "D": ["vt_store"],
    }
    for d in deps.values():
        assert d.deployment.router == f"tls/{a.addr}:7447"
        assert d.deployment.mode == "client"
        assert d.security.mtls
    assert deps["B"].services["robot_agent"].instance_ids() == ["robots0-1"]
    assert deps["C"].services["robot_agent"].instance_ids() == ["robots2-3"]
    assert deps["B"].services["robot_agent"].role == "agent-{id}"
    assert deps["D"].services["vt_store"].instance_ids() == ["vt1", "vt2"]
    world = deps["A"].services["world_sim"].args
    assert "robots0-1=0,1" in world
    assert "robots2-3=2,3" in world
    acl = json.loads((sec / "acl.json").read_text())
    subjects = {s["id"] for s in acl["subjects"]}
    assert {f"agent-{agent}" for agent in FLEET} <= subjects
    for agent in FLEET:
        assert (sec / "certs" / f"agent-{agent}.pem").exists()
