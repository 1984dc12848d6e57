"""World parameters by name and the layouts' start and end points."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from services.world_sim.layout import layout_for_field, min_separation
from services.world_sim.params import WorldParams, param_table


def test_parameters_are_set_by_name_and_unknown_names_are_refused_with_the_valid_ones() -> None:
    p = WorldParams.from_params({"fan_period_s": 6, "substeps": 20, "turn_rate_deg_s": "instant"})
    assert p.fan_period_s == 6.0
    assert p.substeps == 20
    assert p.dt_s == 0.025
    assert math.isinf(p.turn_rate_rad_s)
    with pytest.raises(ValueError, match=r"unknown world parameter 'fan_period'.*fan_period_s"):
        WorldParams.from_params({"fan_period": 6})
    with pytest.raises(ValueError, match="outside"):
        WorldParams.from_params({"tau_rise_s": -1})
    with pytest.raises(ValueError, match="not a number"):
        WorldParams.from_params({"tau_rise_s": "fast"})
    with pytest.raises(ValueError, match="whole number"):
        WorldParams.from_params({"substeps": 2.5})


def test_every_parameter_has_a_unit_and_a_meaning() -> None:
    table = param_table()
    for name in WorldParams.names():
        assert f"`{name}`" in table


@pytest.mark.parametrize("field", ["M", "S", "N"])
@pytest.mark.parametrize("n", [1, 4, 8, 16, 64, 256])
def test_start_points_exist_for_any_crowd_and_never_overlap(field: str, n: int) -> None:
    lay = layout_for_field(field)
    starts, ends = lay.robot_points(n)
    assert len(starts) == len(ends) == n
    assert min_separation(starts) >= 2 * 0.15
    parked_apart = [e for i, e in enumerate(ends) if e != starts[i]]
    assert min_separation(parked_apart + starts) >= 2 * 0.15 or len(parked_apart) < 2
    for x, y in starts + ends:
        assert 0.15 <= x <= lay.x_m - 0.15
        assert 0.15 <= y <= lay.y_m - 0.15
    assert starts[:4] == list(lay.starts[: min(n, 4)])
    assert lay.robot_points(n) == (starts, ends)  # deterministic


def test_study_sizes_get_their_own_parking_places() -> None:
    for field in "MSN":
        starts, ends = layout_for_field(field).robot_points(16)
        assert all(s != e for s, e in zip(starts, ends, strict=True))


def test_controlled_layout_matches_spec() -> None:
    lay = layout_for_field("M")
    assert lay.jets[0].at == (0.0, 2.5)
    assert lay.jets[0].axis_rad == 0.0
    assert lay.source == (1.0, 2.5)
    assert all(abs(x - 6.0) < 0.01 for x, _ in lay.starts)
    nat = layout_for_field("N")
    assert all(j.at[1] == 0.0 for j in nat.jets)
    assert nat.source[1] < 1.0
    assert np.mean([y for _, y in nat.starts]) > 3.0


def test_the_docs_list_every_parameter_as_the_code_defines_it() -> None:
    doc = (Path(__file__).resolve().parents[3] / "docs" / "world_sim.md").read_text("utf-8")
    for row in param_table().splitlines()[2:]:
        assert row in doc, f"docs/world_sim.md is out of date: {row}"


@pytest.mark.parametrize("field", ["M", "S", "N"])
def test_study_crowds_park_apart_and_start_with_room_to_leave(field: str) -> None:
    # End points beyond the listed four keep two radii plus d_th (0.45 m) from every other end
    # point (no parked robot repels or boxes in an arriving one); starts keep 0.6 m.
    lay = layout_for_field(field)
    for n in (8, 16):
        starts, ends = lay.robot_points(n)
        for i in range(4, n):
            others = [e for j, e in enumerate(ends) if j != i]
            assert min(math.dist(ends[i], e) for e in others) >= 2 * 0.15 + 0.45
        assert min_separation(starts) >= 0.6 - 1e-9
        assert min_separation(starts + ends) >= 2 * 0.15 + 0.1
