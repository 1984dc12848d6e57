"""A contextual bandit over the Track-Out bias: linear Thompson sampling, numpy only.

The example learner of docs/research_api.md. Each Track-Out decision is one round: the context
is a few features of the observation (``features``), the arm one of Eq. 5's M biases, the payoff
the paper's r = lambda - T_L on re-contact and 0 otherwise (Eq. 2), scaled by 1/lambda. Per arm
a Bayesian linear regression (prior N(0, I / prior_precision), noise variance ``noise``):

    A_a = prior_precision * I + sum phi phi^T,   b_a = sum r phi,   mean_a = A_a^-1 b_a

Training samples theta_a ~ N(mean_a, noise * A_a^-1) and plays argmax_a theta_a . phi; the
trained policy (``BanditPolicy``, what ``policy`` runs in ``cpt campaign``) plays the posterior
mean, so it is deterministic and draws nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from services.research.observation import HISTORY_CYCLES, Obs

_H0 = 14  # first detection-history entry of an observation (services/research/observation.py)
N_FEATURES = 6


def features(obs: Obs) -> npt.NDArray[np.float64]:
    """The bandit's context: bias 1; the wind's turn since the loss (sin, cos - 1 of the angle
    from the averaged wind at the loss to the one now); the offset from the loss point along and
    across the loss's wind (m); the share of the last H cycles with a detection."""
    o = obs.astype(np.float64)
    c_l, s_l = o[4], o[5]  # unit vector of psi_L (downwind)
    u, v = o[8], o[9]  # the averaged wind now
    speed = math.hypot(u, v)
    if speed > 1e-9:
        cos_d = (u * c_l + v * s_l) / speed
        sin_d = (c_l * v - s_l * u) / speed
    else:
        cos_d, sin_d = 1.0, 0.0
    dx, dy = o[10], o[11]
    along = dx * c_l + dy * s_l
    across = -dx * s_l + dy * c_l
    rate = float(o[_H0 : _H0 + HISTORY_CYCLES].mean())
    return np.array([1.0, sin_d, cos_d - 1.0, along, across, rate])


@dataclass
class LinearTS:
    n_arms: int
    prior_precision: float = 1.0
    noise: float = 0.25

    def __post_init__(self) -> None:
        d = N_FEATURES
        self.a = np.stack([np.eye(d) * self.prior_precision for _ in range(self.n_arms)])
        self.b = np.zeros((self.n_arms, d))
        self.n = np.zeros(self.n_arms, dtype=np.int64)

    def sample_arm(self, obs: Obs, rng: np.random.Generator) -> int:
        phi = features(obs)
        scores = np.empty(self.n_arms)
        for i in range(self.n_arms):
            cov = self.noise * np.linalg.inv(self.a[i])
            mean = np.linalg.solve(self.a[i], self.b[i])
            scores[i] = rng.multivariate_normal(mean, cov) @ phi
        return int(np.argmax(scores))

    def update(self, obs: Obs, arm: int, payoff: float) -> None:
        phi = features(obs)
        self.a[arm] += np.outer(phi, phi)
        self.b[arm] += payoff * phi
        self.n[arm] += 1

    def policy(self) -> BanditPolicy:
        means = np.stack([np.linalg.solve(self.a[i], self.b[i]) for i in range(self.n_arms)])
        return BanditPolicy(means)


class BanditPolicy:
    """The trained bandit as a policy: obs -> the arm of the highest posterior mean payoff."""

    def __init__(self, means: npt.NDArray[np.float64]) -> None:
        self.means = np.asarray(means, dtype=np.float64)

    def __call__(self, obs: Obs) -> int:
        return int(np.argmax(self.means @ features(obs)))

    def save(self, path: Path) -> None:
        np.save(path, self.means)


def load(path: str) -> BanditPolicy:
    """The policy saved at ``path`` (``--set policy=services.research.bandit:load
    --set policy_arg=PATH``)."""
    return BanditPolicy(np.load(path))
