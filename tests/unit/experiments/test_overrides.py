"""--set / --config routing of run settings to the request, the agent and the world."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.experiments.overrides import OverrideError, from_sets, from_toml, parse_value


def test_values_parse_as_bool_int_float_or_text() -> None:
    assert [parse_value(v) for v in ("true", "False", "18", "0.5", "instant")] == [
        True,
        False,
        18,
        0.5,
        "instant",
    ]


def test_bare_names_go_where_they_are_known_and_shared_limits_to_both() -> None:
    o = from_sets(["lambda=10", "fan_period_s=48", "n_robots=8", "v_max_m_s=0.2", "lambda=26"])
    assert o.params == {"lambda": 26, "v_max_m_s": 0.2}
    assert o.world == {"fan_period_s": 48, "v_max_m_s": 0.2}
    assert o.request == {"n_robots": 8}


def test_prefixes_force_a_side() -> None:
    o = from_sets(["world.v_max_m_s=0.3", "agent.turn_rate_deg_s=90", "run.time_limit_s=60"])
    assert (o.world, o.params, o.request) == (
        {"v_max_m_s": 0.3},
        {"turn_rate_deg_s": 90},
        {"time_limit_s": 60},
    )


@pytest.mark.parametrize("item", ["lamda=10", "world.lambda=10", "noequals", "x.lambda=1"])
def test_unknown_or_misplaced_names_are_refused(item: str) -> None:
    with pytest.raises(OverrideError):
        from_sets([item])


def test_toml_top_level_and_tables(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("min_nearby = 4\n[world]\nfan_period_s = 12.0\n[run]\nn_robots = 8\n")
    o = from_toml(f)
    assert (o.params, o.world, o.request) == (
        {"min_nearby": 4},
        {"fan_period_s": 12.0},
        {"n_robots": 8},
    )
    f.write_text("[fan]\nx = 1\n")
    with pytest.raises(OverrideError, match="table"):
        from_toml(f)
