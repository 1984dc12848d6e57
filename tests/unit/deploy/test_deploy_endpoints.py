"""Issue 12 defects that a deployment file alone decides: where local children connect when the
router listens on a specific address, and which session mode a secured deployment uses."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.deployment import Deployment, DeploymentError, load, override, reaches


def _connect(d: Deployment) -> set[str]:
    out = set()
    for inst in d.instances():
        argv = inst.argv(d)
        if "--connect" in argv:
            out.add(argv[argv.index("--connect") + 1])
    return out


def _listen(d: Deployment) -> list[str]:
    (router,) = [i for i in d.instances() if i.service == "router"]
    argv = router.argv(d)
    return argv[argv.index("--listen") + 1].split(",")


@pytest.mark.parametrize(
    ("listen", "expected"),
    [
        ("tcp/10.47.0.1:7447", "tcp/10.47.0.1:7447"),  # a specific address: connect there
        ("tcp/0.0.0.0:7500", "tcp/127.0.0.1:7500"),  # every address: loopback reaches it
    ],
)
def test_router_listen_moves_the_local_children_where_the_router_listens(
    listen: str, expected: str
) -> None:
    d = override(load(), router_listen=[listen])
    assert _connect(d) == {expected}
    assert all(reaches(c, _listen(d)) for c in _connect(d))


def test_a_file_whose_services_cannot_reach_its_router_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "d.toml"
    f.write_text(
        '[deployment]\nrouter = "tcp/127.0.0.1:7447"\nrouter_listen = ["tcp/10.47.0.1:7447"]\n'
        '[services.router]\nmodule = "services.runtime.router"\n'
    )
    with pytest.raises(DeploymentError, match="nothing listens"):
        load(f)


def test_authenticated_deployments_run_their_services_as_clients(tmp_path: Path) -> None:
    (tmp_path / "pw").write_text("x\n")
    f = tmp_path / "d.toml"
    body = '[services.vt_store]\nmodule = "services.vt_store"\n'
    f.write_text('[security]\nuser = "u"\npassword_file = "pw"\n' + body)
    d = load(f)
    argv = d.instances()[0].argv(d)
    assert argv[argv.index("--mode") + 1] == "client"
    f.write_text(body)
    d = load(f)
    argv = d.instances()[0].argv(d)
    assert argv[argv.index("--mode") + 1] == "peer"  # the open default is unchanged
    f.write_text('[deployment]\nmode = "peer"\n[security]\nuser = "u"\n' + body)
    with pytest.raises(DeploymentError, match="past the router"):
        load(f)
