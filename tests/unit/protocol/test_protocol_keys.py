"""Key expressions: layout, validation of ids, wildcards that match exactly one chunk."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import DEFAULT_KEYS, Keys, ProtocolError, check_id


def test_layout() -> None:
    k = Keys()
    assert k.base == "cpt/v1"
    assert k.alive("robot_agent", 3) == "cpt/v1/alive/robot_agent/3"
    assert k.alive_all() == "cpt/v1/alive/*/*"
    assert k.alive_all("vt_store") == "cpt/v1/alive/vt_store/*"
    assert k.obs("r1", 2) == "cpt/v1/run/r1/robot/2/obs"
    assert k.cmd("r1", 2) == "cpt/v1/run/r1/robot/2/cmd"
    assert k.event() == "cpt/v1/run/*/robot/*/event"
    assert k.truth("r1") == "cpt/v1/run/r1/truth"
    assert k.run_start("r1") == "cpt/v1/run/r1/start"
    assert k.runs_active() == "cpt/v1/sim/*/runs"
    assert k.vt("db1", "near") == "cpt/v1/vt/db1/near"
    assert k.vt("*", "replica/r2", "stats") == "cpt/v1/vt/*/replica/r2/stats"
    assert k.tracker("runs", "**") == "cpt/v1/tracker/runs/**"
    assert k.diag("echo", "e1", "ping") == "cpt/v1/diag/echo/e1/ping"
    assert k == DEFAULT_KEYS


def test_root_is_configurable() -> None:
    assert Keys("lab2/exp").obs("r", 0) == "lab2/exp/v1/run/r/robot/0/obs"
    for bad in ("", "a//b", "/a", "a/", "a*", "a/**", "a?b", "a b"):
        with pytest.raises(ProtocolError, match="bad_root"):
            Keys(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a b", "a?x=1", "$*", "#", "é", "x" * 65])
def test_ids_are_single_plain_chunks(bad: str) -> None:
    with pytest.raises(ProtocolError) as info:
        check_id(bad)
    assert info.value.code == "bad_id"
    with pytest.raises(ProtocolError):
        DEFAULT_KEYS.alive("robot_agent", bad)
    if bad != "*":  # run and robot may be "*" on purpose (subscriptions)
        with pytest.raises(ProtocolError):
            DEFAULT_KEYS.obs(bad, 1)


@pytest.mark.parametrize("bad", ["", "a?b", "a//b", "$*", "x y"])
def test_vt_and_tracker_chunks_are_validated(bad: str) -> None:
    with pytest.raises(ProtocolError):
        DEFAULT_KEYS.vt("db", bad)
    with pytest.raises(ProtocolError):
        DEFAULT_KEYS.tracker(bad)


@given(st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True), st.integers(0, 4095))
def test_chunks_after_base_inverts_building(run: str, robot: int) -> None:
    key = DEFAULT_KEYS.cmd(run, robot)
    assert DEFAULT_KEYS.chunks_after_base(key) == ["run", run, "robot", str(robot), "cmd"]


def test_foreign_key() -> None:
    with pytest.raises(ProtocolError, match="foreign_key"):
        DEFAULT_KEYS.chunks_after_base("other/v1/run/x")
