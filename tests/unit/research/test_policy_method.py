"""Policies as Track-Out methods: the observation the agent builds is the environment's at every
decision of a run, the action's meaning, and the refusal of a policy that cannot load."""

from __future__ import annotations

import math
import operator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.experiments import inproc
from services.research.fleet_env import FleetEnv
from services.research.observation import bias_of
from services.research.policy_method import load_policy
from services.research.trackout_env import TrackOutEnv, make_request
from services.robot_agent import AgentParams, ParamError
from services.robot_agent.vtf import action_biases

PARAMS = AgentParams()


@pytest.mark.slow
def test_the_agent_sees_at_every_decision_what_the_environment_gave(method_plugins: Path) -> None:
    from cpt_test_methods import policies  # type: ignore[import-not-found]

    run = {"n_robots": 3, "time_limit_s": 200.0}
    params = {"policy": "cpt_test_methods.policies:recording"}
    policies.SEEN.clear()
    result = inproc.run(make_request(21, others="policy", params=params, **run))  # type: ignore[arg-type]
    in_campaign = list(policies.SEEN)
    policies.SEEN.clear()
    env = TrackOutEnv(others="policy", params=params, **run)  # type: ignore[arg-type]
    obs, _ = env.reset(seed=21)
    while True:
        policies.SEEN.append(obs.copy())
        obs, _, term, trunc, _ = env.step(policies.choose(obs))
        if term or trunc:
            break
    in_env = list(policies.SEEN)
    # In robot id order per cycle: robot 0's decisions (the environment's) interleave with the
    # others'; the environment stops when robot 0 reaches the source, so it is a prefix.
    assert len(in_env) > 5
    assert len(in_env) <= len(in_campaign)
    for a, b in zip(in_campaign, in_env, strict=False):
        np.testing.assert_array_equal(a, b)
    assert env.run is not None
    mine = [t for t in env.run.records if t.robot == 0]
    theirs = [t for t in result.trackouts if t.robot == 0][: len(mine)]
    assert mine == theirs


@pytest.mark.slow
def test_the_fleet_sees_what_the_agents_see_over_the_shared_database(
    method_plugins: Path,
) -> None:
    from cpt_test_methods import policies

    run = {"n_robots": 4, "time_limit_s": 200.0}
    params = {"policy": "cpt_test_methods.policies:recording"}
    policies.SEEN.clear()
    request = make_request(21, others="cpolicy", params=params, name="fleet", **run)  # type: ignore[arg-type]
    result = inproc.run(request)
    in_campaign = list(policies.SEEN)
    policies.SEEN.clear()
    env = FleetEnv(method="cpolicy", params=params, **run)  # type: ignore[arg-type]
    obs, infos = env.reset(seed=21)
    in_env = []
    while env.agents:
        in_env += [obs[a] for a in sorted(env.agents) if infos[a]["deciding"]]  # robot order
        obs, _, _, _, infos = env.step({a: policies.choose(obs[a]) for a in env.agents})
    assert len(in_env) == len(in_campaign) > 10
    for a, b in zip(in_campaign, in_env, strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(o[-1] > 0 for o in in_env)  # some decision saw VTs of the shared database
    assert env.run is not None
    key = operator.attrgetter("robot", "index")
    assert sorted(env.run.records, key=key) == sorted(result.trackouts, key=key)


@given(st.integers(0, PARAMS.n_actions - 1))
def test_an_index_is_an_eq5_bias(i: int) -> None:
    assert bias_of(i, PARAMS) == action_biases(PARAMS.n_actions, PARAMS.beta_bar_rad)[i]
    assert bias_of(np.int64(i), PARAMS) == bias_of(i, PARAMS)


@given(st.floats(-3.0, 3.0))
def test_a_number_is_a_clipped_fraction_of_beta_bar(x: float) -> None:
    b = bias_of(np.array([x], np.float32), PARAMS)
    assert abs(b) <= PARAMS.beta_bar_rad
    assert math.isclose(b, max(-1.0, min(1.0, float(np.float32(x)))) * PARAMS.beta_bar_rad)


@pytest.mark.parametrize("bad", [8, -1, True, [0, 1], math.nan])
def test_an_action_out_of_range_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="action"):
        bias_of(bad, PARAMS)


@pytest.mark.parametrize(
    ("ref", "arg"),
    [("no_colon", ""), ("services.nowhere:x", ""), ("math:nothing", ""), ("math:pi", "")],
)
def test_a_policy_that_cannot_load_is_a_param_error(ref: str, arg: str) -> None:
    with pytest.raises(ParamError, match="policy"):
        load_policy(ref, arg)


def test_a_policy_run_without_a_policy_is_refused() -> None:
    with pytest.raises(ParamError, match="needs the run parameter policy"):
        inproc.run(make_request(1, others="policy", n_robots=1, time_limit_s=60.0))
