"""``cpt_vtf/TrackOut-v0`` and ``cpt_vtf/TrackOutCycle-v0``: the Track-Out problem as Gymnasium
environments (docs/research_api.md).

An episode is one run of the world with ``n_robots`` robots; the controlled robot (``robot``)
decides, the others run the method ``others``. TrackOut-v0 steps once per Track-Out of the
controlled robot: the observation is ``observation.observation`` at its start (T_L = 3), the
action the bias (Eq. 5's index, or ``continuous=True``: a number in [-1, 1] of beta_bar), the
reward r = lambda - T_L when that Track-Out re-contacts the plume and 0 otherwise (Eq. 2).
TrackOutCycle-v0 steps once per cycle of a Track-Out (at most lambda - 2 per Track-Out): the
action is the heading, an offset in [-1, 1] of pi from upwind of the loss (psi_L + pi), and the
reward of a Track-Out comes with the step that ends it. Between decisions the run goes on by
itself (track-in, casting, the other robots). The episode terminates when the controlled robot
reaches the source (home) or the run ends, and is truncated by the run's time limit.

``reset(seed=s)`` runs the world of seed s (``RunRequest.seed``; seeds 9000 and above are held
out for evaluation); ``reset()`` draws a development seed below 9000 from the environment's
generator.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from protocol.messages import ParamValue, RunRequest
from services.research.observation import Obs, observation_bounds
from services.research.paused_run import Level, Pause, PausedRun
from services.robot_agent import AgentParams

DEV_SEEDS = 9000  # reset() without a seed draws below this (docs/research_api.md)


def make_request(
    seed: int,
    *,
    field: str = "S",
    n_robots: int = 4,
    others: str = "bus",
    time_limit_s: float = 600.0,
    params: dict[str, ParamValue] | None = None,
    world: dict[str, ParamValue] | None = None,
    name: str = "gym",
) -> RunRequest:
    return RunRequest.model_validate(
        {
            "run": f"{name}-{seed}",
            "field": field,
            "method": others,
            "n_robots": n_robots,
            "seed": seed,
            "time_limit_s": time_limit_s,
            "params": dict(params or {}),
            "world": dict(world or {}),
        }
    )


class _RunEnv(gym.Env[Obs, Any]):
    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)
    level: Level = "trackout"

    def __init__(
        self,
        field: str = "S",
        n_robots: int = 4,
        others: str = "bus",
        method: str = "policy",
        robot: int = 0,
        continuous: bool = False,
        time_limit_s: float = 600.0,
        params: dict[str, ParamValue] | None = None,
        world: dict[str, ParamValue] | None = None,
    ) -> None:
        self.options = {
            "field": field,
            "n_robots": n_robots,
            "others": others,
            "time_limit_s": time_limit_s,
            "params": dict(params or {}),
            "world": dict(world or {}),
        }
        self.method = method
        self.robot = robot
        self.params = AgentParams.from_params(dict(params or {}), method)
        low, high = observation_bounds(self.params)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space: spaces.Space[Any] = (
            spaces.Box(-1.0, 1.0, (1,), np.float32)
            if continuous or self.level == "cycle"
            else spaces.Discrete(self.params.n_actions)
        )
        self.run: PausedRun | None = None
        self._over = True
        self._zero = np.zeros(self.observation_space.shape, dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        super().reset(seed=seed)
        run_seed = seed if seed is not None else int(self.np_random.integers(0, DEV_SEEDS))
        request = make_request(run_seed, **self.options)  # type: ignore[arg-type]
        self.run = PausedRun(request, [self.robot], self.method, self.level)
        pause = self.run.begin()
        obs, _, terminated, truncated, info = self._answer(pause)
        info["seed"] = run_seed
        self._over = terminated or truncated  # a run without a decision: one empty step
        return obs, info

    def step(self, action: Any) -> tuple[Obs, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.run is None:
            raise RuntimeError("call reset() first")
        if self._over:
            self._over = False
            return self._zero.copy(), 0.0, True, False, {}
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        value = int(action) if isinstance(self.action_space, spaces.Discrete) else action
        return self._answer(self.run.resume({self.robot: value}))

    def _answer(self, pause: Pause) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        r = float(pause.rewards.get(self.robot, 0.0))
        mine = [d for d in pause.decisions if d.robot == self.robot]
        if mine:
            return mine[0].observation, r, False, False, {"k": self._k()}
        truncated = pause.ended is not None and pause.ended.reason == "timeout"
        terminated = not truncated
        return self._zero.copy(), r, terminated, truncated, {"k": self._k()}

    def _k(self) -> int:
        assert self.run is not None
        return self.run.k


class TrackOutEnv(_RunEnv):
    """One step per Track-Out decision of the controlled robot."""

    level: Level = "trackout"


class TrackOutCycleEnv(_RunEnv):
    """One step per cycle of the controlled robot's Track-Outs (the heading)."""

    level: Level = "cycle"
