"""Test-only policies for the research API's policy methods (``--set policy=...``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

SEEN: list[npt.NDArray[np.float32]] = []  # what ``recording`` was shown, in order (in process)


def choose(obs: npt.NDArray[np.float32]) -> int:
    """A bias index that depends on the observation (position, time, VTs near)."""
    return (
        int(abs(float(obs[0]) * 10.0 + float(obs[1]) * 7.0 + float(obs[13]) + float(obs[-1]))) % 8
    )


def recording(obs: npt.NDArray[np.float32]) -> int:
    SEEN.append(np.array(obs, copy=True))
    return choose(obs)
