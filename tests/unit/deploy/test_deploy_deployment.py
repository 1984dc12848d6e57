"""Deployment files and ``cpt up`` overrides (no processes started)."""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.cli import COMMANDS, main, parser
from deploy.deployment import DEFAULT_FILE, DeploymentError, Security, load, override
from services.runtime import add_session_args, settings_from_args


def test_default_file_starts_the_router_first_and_only_existing_modules() -> None:
    d = load()
    insts = d.instances()
    assert insts[0].label == "router/0"
    assert insts[0].argv(d)[:1] == ["services.runtime.router"]
    assert "--listen" in insts[0].argv(d)
    for inst in insts[1:]:
        argv = inst.argv(d)
        assert argv[argv.index("--connect") + 1] == "tcp/127.0.0.1:7447"
        assert argv[argv.index("--id") + 1] == inst.instance
        assert importlib.util.find_spec(inst.spec.module) is not None  # nothing faked


def test_subset_on_another_machine() -> None:
    d = override(load(), only=["robot_agent"], connect="tcp/10.0.0.5:7447", robots="4-7")
    (inst,) = d.instances()
    argv = inst.argv(d)
    assert inst.label == "robot_agent/robots4-7"
    assert argv[argv.index("--mode") + 1] == "client"  # through the remote router
    assert argv[argv.index("--connect") + 1] == "tcp/10.0.0.5:7447"
    assert argv[-2:] == ["--robots", "4-7"]
    assert argv.count("--robots") == 1


def test_router_port_and_counts() -> None:
    d = override(load(), router="tcp/127.0.0.1:7600", counts={"vt_store": 2})
    labels = [i.label for i in d.instances()]
    assert labels[:3] == ["router/0", "vt_store/vt0", "vt_store/vt1"]
    assert "tcp/127.0.0.1:7600" in d.instances()[0].argv(d)


def test_security_flags_reach_children_and_router_only_parts_the_router(tmp_path: Path) -> None:
    f = tmp_path / "secure.toml"
    f.write_text(
        """
[deployment]
router = "tls/10.0.0.5:7447"
router_listen = ["tls/0.0.0.0:7447"]
[security]
tls_ca = "certs/ca.pem"
mtls = true
user = "cpt"
password_file = "pw"
auth_dictionary = "users.txt"
[services.router]
module = "services.runtime.router"
[services.echo]
module = "services.runtime.echo"
count = 2
id_prefix = "e"
args = ["--shutdown-s", "1"]
"""
    )
    d = load(f)
    router, e0, e1 = d.instances()
    ra, ea = router.argv(d), e0.argv(d)
    assert ra[ra.index("--listen") + 1] == "tls/0.0.0.0:7447"
    assert ra[ra.index("--tls-ca") + 1] == str(tmp_path / "certs" / "ca.pem")
    assert "--auth-dictionary" in ra
    assert "--auth-dictionary" not in ea
    assert "--tls-mtls" in ea
    assert ea[ea.index("--user") + 1] == "cpt"
    assert ea[ea.index("--connect") + 1] == "tls/10.0.0.5:7447"
    assert e1.instance == "e1"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("[services.ghost]\nmodule = 'services.ghost'\n", "does not exist"),
        (
            "[services.x]\nmodule = 'services.runtime.echo'\nids = ['a/b']\n",
            "not a valid key chunk",
        ),
        (
            "[services.x]\nmodule = 'services.runtime.echo'\nids = ['a']\ncount = 2\n",
            "either ids or count",
        ),
        ("[services.x]\nmodule = 'services.runtime.echo'\nids = ['a', 'a']\n", "duplicate"),
        ("[services.x]\nmodul = 'services.runtime.echo'\n", "module"),
        ("not toml [", "not valid TOML"),
    ],
)
def test_bad_files_are_refused_with_reasons(tmp_path: Path, text: str, reason: str) -> None:
    f = tmp_path / "d.toml"
    f.write_text(text)
    with pytest.raises(DeploymentError, match=reason):
        load(f)


def test_bad_overrides() -> None:
    with pytest.raises(DeploymentError, match="no service nope"):
        override(load(), only=["nope"])
    with pytest.raises(DeploymentError, match="no service nope"):
        override(load(), counts={"nope": 1})
    with pytest.raises(DeploymentError, match="no deployment file"):
        load("/nonexistent/d.toml")


def test_cli_dispatches_every_command_module(capsys: pytest.CaptureFixture[str]) -> None:
    assert list(COMMANDS)[:3] == ["deploy.up", "deploy.status", "deploy.router_cmd"]
    names = set(parser()._subparsers._group_actions[0].choices)  # type: ignore[union-attr,arg-type]
    assert {"up", "status", "router"} <= names
    assert main(["up", "--dry-run"]) == 0
    assert "router/0: python -m services.runtime.router" in capsys.readouterr().out
    assert main([]) == 2
    assert DEFAULT_FILE.exists()


def test_cli_names_match_what_each_module_registers() -> None:
    """A command imports only its own module: the table saying which module owns which
    command must be exactly what the modules register."""
    every: set[str] = set()
    for module, names in COMMANDS.items():
        sub = parser(names[0])._subparsers._group_actions[0].choices  # type: ignore[union-attr]
        assert set(sub) == set(names), module  # type: ignore[arg-type]
        every |= set(names)
    full = parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert set(full) == every  # type: ignore[arg-type]


def test_cpt_up_imports_neither_the_experiments_nor_the_viewer() -> None:
    """``cpt up`` (every deployment's start) loads only what it runs."""
    code = (
        "import sys; from deploy.cli import main; main(['up', '--dry-run']); "
        "heavy = [m for m in ('matplotlib', 'scipy', 'services.experiments', "
        "'services.viewer.service', 'services.world_sim.world') if m in sys.modules]; "
        "print('HEAVY', heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert "HEAVY []" in out


def test_a_deployments_zenoh_config_reaches_each_child_as_its_session_flag() -> None:
    """The deployment file's ``zenoh_config`` is passed on as ``--zenoh-config``, the flag every
    service's session parser reads (``--config`` is the experiments' TOML and refused there)."""
    flags = Security(zenoh_config="base.json5").flags(router=False)
    assert flags == ["--zenoh-config", "base.json5"]
    p = argparse.ArgumentParser()
    add_session_args(p)
    assert settings_from_args(p.parse_args(flags)).config_file == "base.json5"
