import math

import pytest

from services.robot_agent.params import WIRE_NAMES, AgentParams, ParamError


def test_defaults_are_spec_3_6() -> None:
    p = AgentParams.from_params({}, "vtf")
    assert p.lambda_cycles == 18
    assert p.delta == 0.5
    assert (p.epsilon, p.gamma, p.alpha) == (0.01, 0.9, 0.5)
    assert p.n_actions == 8
    assert p.beta_bar_rad == pytest.approx(math.pi / 2)
    assert p.fifo_n == 200
    assert p.v_max_m_s == 0.15
    assert (p.d_th_m, p.d_big_m, p.d_ss_m) == (0.45, 4.0, 0.8)
    assert p.bus_bias_rad == pytest.approx(math.radians(10))
    assert p.turn_rate_rad_s == pytest.approx(math.radians(30))
    assert p.min_nearby == 8
    assert p.sector_apex == "start"
    assert p.detection_margin == 4.0
    assert not p.store_failures


@pytest.mark.parametrize("method", ["vtf+", "cvtf+"])
def test_plus_variants_gate_at_one(method: str) -> None:
    assert AgentParams.from_params({}, method).min_nearby == 1
    assert AgentParams.from_params({"min_nearby": 3}, method).min_nearby == 3


def test_min_nearby_follows_m() -> None:
    assert AgentParams.from_params({"M": 6}, "cvtf").min_nearby == 6


def test_wire_names_convert_units() -> None:
    p = AgentParams.from_params(
        {"lambda": 10, "beta_bar_deg": 45, "turn_rate_deg_s": 60.0, "sector_apex": "query"}, "bus"
    )
    assert p.lambda_cycles == 10
    assert p.beta_bar_rad == pytest.approx(math.pi / 4)
    assert p.turn_rate_rad_s == pytest.approx(math.pi / 3)
    assert p.sector_apex == "query"
    assert "store_failures" in WIRE_NAMES


def test_unknown_name_is_refused_with_the_known_ones() -> None:
    with pytest.raises(ParamError, match=r"unknown robot-agent parameter 'lamda'.*lambda"):
        AgentParams.from_params({"lamda": 10}, "vtf")


@pytest.mark.parametrize(
    ("params", "text"),
    [
        ({"M": 7}, "M must be an even"),
        ({"epsilon": 1.5}, "epsilon"),
        ({"lambda": 2.5}, "expected an integer"),
        ({"store_failures": 1}, "true or false"),
        ({"sector_apex": "middle"}, "sector_apex"),
        ({"beta_bar_deg": 120}, "beta_bar_deg"),
        ({"delta": "x"}, "expected a number"),
    ],
)
def test_bad_values_are_refused(params: dict, text: str) -> None:
    with pytest.raises(ParamError, match=text):
        AgentParams.from_params(params, "vtf")


def test_unknown_method() -> None:
    with pytest.raises(ParamError, match="unknown method"):
        AgentParams.from_params({}, "zigzag")
