"""Track-Out methods as plug-ins: the registry, the families, and a method defined only in the
tests (``tests/plugins/cpt_test_methods``, found through the ``cpt_vtf.methods`` entry point)
running a small campaign in process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from protocol.messages import RunRequest
from protocol.methods import (
    BUILTIN_FAMILIES,
    BUILTIN_METHODS,
    Family,
    RegistryError,
    UnknownMethod,
    check_builtin_table,
    family_of,
    known_methods,
)
from services.experiments.inproc import run
from services.robot_agent import AgentParams, ParamError
from services.robot_agent.methods.registry import BUILTIN, check_builtin_classes, method_class
from services.world_sim.world import World


def test_every_builtin_method_has_its_module_and_declared_family() -> None:
    assert set(BUILTIN) == set(BUILTIN_FAMILIES)
    for name, cls in BUILTIN.items():
        assert cls.family == family_of(name)
    assert family_of("cvtf+") == Family(learns=True, shares_db=True)
    assert family_of("vtf") == Family(learns=True)
    assert not family_of("stay").learns


def test_registry_checks_raise_rather_than_assert() -> None:
    """The consistency checks run at import and must survive ``python -O``: real raises."""
    check_builtin_table(BUILTIN_FAMILIES, BUILTIN_METHODS)
    check_builtin_classes(BUILTIN, BUILTIN_FAMILIES)
    dropped = {m: f for m, f in BUILTIN_FAMILIES.items() if m != "stay"}
    with pytest.raises(RegistryError, match="one entry per built-in name"):
        check_builtin_table(dropped, BUILTIN_METHODS)
    reordered = dict(reversed(BUILTIN_FAMILIES.items()))
    with pytest.raises(RegistryError, match="same order"):
        check_builtin_table(reordered, BUILTIN_METHODS)
    with pytest.raises(RegistryError, match="without a class: \\['stay'\\]"):
        check_builtin_classes({m: c for m, c in BUILTIN.items() if m != "stay"}, BUILTIN_FAMILIES)
    wrong = {**BUILTIN_FAMILIES, "vtf": Family()}
    with pytest.raises(RegistryError, match="'vtf' is Family"):
        check_builtin_classes(BUILTIN, wrong)


def test_registry_checks_run_under_python_O(tmp_path: Path) -> None:
    """Under -O a drifted table still fails at import (an assert would have been stripped)."""
    code = (
        "import typing, protocol.methods as m\n"
        "t = dict(m.BUILTIN_FAMILIES); t.pop('stay')\n"
        "try:\n    m.check_builtin_table(t, typing.get_args(m.BuiltinMethod))\n"
        "except m.RegistryError: print('refused')\n"
    )
    out = subprocess.run(
        [sys.executable, "-O", "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "refused"


def test_plus_methods_set_their_gate_unless_the_request_does() -> None:
    p = AgentParams.from_params({}, "cvtf+")
    assert (p.min_nearby, p.gate_on) == (1, "associated")
    p = AgentParams.from_params({"min_nearby": 3}, "vtf+")
    assert (p.min_nearby, p.gate_on) == (3, "associated")
    p = AgentParams.from_params({"M": 6}, "vtf")
    assert (p.min_nearby, p.gate_on) == (6, "nearby")


def test_an_unknown_method_is_refused_with_the_known_ones_listed() -> None:
    req = RunRequest(run="u", field="M", method="nosuch")  # a valid name on the wire
    with pytest.raises(ParamError, match=r"unknown method 'nosuch'.*cvtf"):
        AgentParams.from_params({}, "nosuch")
    with pytest.raises(UnknownMethod, match=r"cpt_vtf\.methods"):
        World(req, sim_id="t")
    with pytest.raises(ValidationError):
        RunRequest(run="u", field="M", method="Not A Name")


def test_the_test_plugin_is_found_through_its_entry_point(method_plugins: Path) -> None:
    assert "probe" in known_methods()
    assert family_of("probe") == Family(learns=True, shares_db=True)
    assert method_class("probe").__module__ == "cpt_test_methods.probe"


def test_a_plugin_method_runs_a_campaign_in_process(method_plugins: Path) -> None:
    results = [
        run(RunRequest(run=f"pl-{i}", field="M", method="probe", seed=40 + i, time_limit_s=120.0))
        for i in range(2)
    ]
    recs = [r for res in results for r in res.trackouts]
    assert recs
    assert all(r.method == "probe" for r in recs)
    assert all(res.started.vt_db is not None for res in results)  # the world gave a shared db
    # The shared database reached the plug-in: some Track-Out started near a stored trail (n_nearby)
    # or ended near one (q_chosen counts the VTs read at the end), written by any robot.
    assert any(r.stored for r in recs)
    assert any(r.n_nearby > 0 for r in recs)
    assert any(r.q_chosen > 0 for r in recs)
    # Same seed, same run.
    again = run(results[0].request)
    assert again.trackouts == results[0].trackouts
