"""The example's bandit: it learns from TrackOut-v0 episodes, and the saved policy runs as the
``policy`` method's callable (loaded by import path and file, as ``cpt campaign --set`` does)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.research.bandit import LinearTS, features
from services.research.example import POLICY_REF, table, train
from services.research.observation import observation_size
from services.research.policy_method import load_policy


def test_linear_ts_prefers_the_arm_that_paid() -> None:
    bandit = LinearTS(n_arms=4)
    obs = np.zeros(observation_size(4), np.float32)
    obs[4] = 1.0  # psi_L along +x, wind now the same
    obs[8] = 0.5
    for _ in range(30):
        for arm in range(4):
            bandit.update(obs, arm, 1.0 if arm == 2 else 0.0)
    assert bandit.policy()(obs) == 2
    rng = np.random.default_rng(0)
    assert sum(bandit.sample_arm(obs, rng) == 2 for _ in range(50)) > 40


def test_features_are_finite_without_wind() -> None:
    phi = features(np.zeros(observation_size(8), np.float32))
    assert np.all(np.isfinite(phi))


@pytest.mark.slow
def test_a_trained_policy_saves_and_loads_as_a_method_policy(tmp_path: Path) -> None:
    bandit, log = train(1, 0, field="S", others="bus", n_robots=2)
    assert log[0][0] == 0
    assert log[0][1] == int(bandit.n.sum()) > 0
    path = tmp_path / "bandit.npy"
    bandit.policy().save(path)
    policy = load_policy(POLICY_REF, str(path))
    obs = np.zeros(observation_size(8), np.float32)
    assert policy(obs) == bandit.policy()(obs)
    assert policy(obs) in range(8)


def test_the_table_shows_every_cell_and_pair() -> None:
    cell = {
        "method": "policy",
        "runs": 2,
        "trackouts": 10,
        "sr": 0.5,
        "sr_ci95": [0.2, 0.8],
        "cys_mean": 7.0,
    }
    diff = {"diff": 0.1, "ci95_lo": -0.1, "ci95_hi": 0.3, "p_le_0": 0.2}
    pair = {"a": "policy", "b": "bus", "seeds": 2, "sr": diff, "cys": diff}
    lines = table({"cells": [cell], "paired": [pair]})
    assert any(line.startswith("| policy | 2 | 10 | 50.0 %") for line in lines)
    assert any(line.startswith("| policy − bus | 2 |") for line in lines)
