"""The research environments: Gymnasium's and PettingZoo's checkers, determinism under a seed,
the cycle-level limit, and that the environments drive the same cores as the in-process runner."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from services.research import TRACKOUT_CYCLE_ID, TRACKOUT_ID
from services.research.fleet_env import FleetEnv
from services.research.trackout_env import TrackOutCycleEnv, TrackOutEnv

pytestmark = pytest.mark.slow
SMALL = {"n_robots": 2, "time_limit_s": 200.0}


@pytest.mark.parametrize("env_id", [TRACKOUT_ID, TRACKOUT_CYCLE_ID])
def test_the_gymnasium_environments_pass_the_env_checker(env_id: str) -> None:
    env = gym.make(env_id, **SMALL)
    check_env(env.unwrapped)
    assert env.unwrapped.spec is not None
    assert env.unwrapped.spec.id == env_id


def test_the_fleet_environment_passes_the_parallel_api_test() -> None:
    parallel_api_test(FleetEnv(n_robots=3, time_limit_s=90.0), num_cycles=1000)


def _episode(env: gym.Env, seed: int, actions: list[int]) -> list[tuple[bytes, float, bool]]:
    obs, _ = env.reset(seed=seed)
    out = [(obs.tobytes(), 0.0, False)]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append((obs.tobytes(), float(r), term or trunc))
        if term or trunc:
            break
    return out


def test_the_same_seed_and_actions_give_the_same_episode() -> None:
    env = TrackOutEnv(**SMALL)
    actions = [int(a) for a in np.random.default_rng(0).integers(0, 8, 40)]
    a = _episode(env, 11, actions)
    b = _episode(env, 11, actions)
    c = _episode(env, 12, actions)
    assert len(a) > 2
    assert a == b
    assert a != c


def test_a_cycle_level_trackout_has_at_most_lambda_minus_two_decisions() -> None:
    env = TrackOutCycleEnv(n_robots=2, time_limit_s=300.0)
    _, info = env.reset(seed=5)
    ks = [info["k"]]
    rewards = 0.0
    while True:
        _, r, term, trunc, info = env.step(np.array([0.0], np.float32))
        rewards += float(r)
        if term or trunc:
            break
        ks.append(info["k"])
    run = env.run
    assert run is not None
    mine = [t for t in run.records if t.robot == 0 and t.outcome != "cut"]
    assert mine
    lam = run.lambda_cycles
    for t in mine:
        inside = [k for k in ks if t.k_start <= k < t.k_end]
        assert inside == list(range(t.k_start, t.k_end))  # every cycle of it was a decision
        assert len(inside) <= lam - 2
    assert rewards == sum(lam - t.t_l for t in mine if t.outcome == "success")


def test_the_trackout_reward_is_lambda_minus_t_l_on_recontact() -> None:
    env = TrackOutEnv(**SMALL)
    successes = 0
    for seed in range(3, 9):  # until some Track-Out re-contacts (a few seeds at most)
        env.reset(seed=seed)
        total = 0.0
        while True:
            _, r, term, trunc, _ = env.step(4)  # beta_5: a small bias
            total += float(r)
            if term or trunc:
                break
        run = env.run
        assert run is not None
        mine = [t for t in run.records if t.robot == 0]
        assert {t.method for t in mine} <= {"policy"}
        assert total == sum(run.lambda_cycles - t.t_l for t in mine if t.outcome == "success")
        successes += sum(t.outcome == "success" for t in mine)
        if successes:
            break
    assert successes


def test_the_fleet_shares_its_trails() -> None:
    env = FleetEnv(n_robots=4, time_limit_s=300.0)
    obs, _ = env.reset(seed=5)
    seen_vts = False
    while env.agents:
        obs, _, _, _, infos = env.step(dict.fromkeys(env.agents, 0))
        seen_vts |= any(infos[a]["deciding"] and obs[a][-1] > 0 for a in obs)
    assert env.run is not None
    assert any(t.stored for t in env.run.records)
    assert seen_vts  # some decision saw a VT another Track-Out stored
