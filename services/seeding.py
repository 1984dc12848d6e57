"""How a run's seed becomes every generator of the run.

One rule, used by every wiring (in-process or over the bus), so that the same seed gives the same
run whichever process draws: the world takes ``SeedSequence([seed, 0])``, robot ``i`` takes
``SeedSequence([seed, 1, i])``. Components that need several streams spawn children from theirs.
"""

from __future__ import annotations

import numpy as np

WORLD_STREAM = 0
ROBOT_STREAM = 1


def world_seed(seed: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, WORLD_STREAM])


def robot_seed(seed: int, robot: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, ROBOT_STREAM, robot])


def robot_rng(seed: int, robot: int) -> np.random.Generator:
    return np.random.default_rng(robot_seed(seed, robot))


TRAINING_STREAM = 2  # a learner trained outside a run (services/research): its own draws


def training_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, TRAINING_STREAM]))
