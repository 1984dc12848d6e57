"""The fleet's Track-Out decisions as a PettingZoo parallel environment (the cVTF setting).

Every robot of the run is an agent (``robot_<i>``) running ``cpolicy`` by default: its
decisions come from the environment, it reads the run's shared database for its observation
(``observation.observation``, the Eq. 6 part included) and stores each successful Track-Out as a
VT with Q = r, so what one robot learns reaches the others (paper Section 3.2). A step is one
cycle in which at least one robot starts a Track-Out; all robots deciding in that cycle decide
at once. ``infos[agent]["deciding"]`` says which: the actions of the others are ignored and
their observation is the one of their latest decision. The reward is r = lambda - T_L of each
robot's Track-Outs that re-contacted since the last step (Eq. 2). A robot terminates when it
reaches the source; all are truncated by the run's time limit.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from protocol.messages import ParamValue
from services.research.observation import Obs, observation_bounds
from services.research.paused_run import Pause, PausedRun
from services.research.trackout_env import DEV_SEEDS, make_request
from services.robot_agent import AgentParams


def agent_name(robot: int) -> str:
    return f"robot_{robot}"


class FleetEnv(ParallelEnv[str, Obs, Any]):  # type: ignore[misc]
    metadata: dict[str, Any] = {"name": "cpt_vtf_fleet_v0", "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        field: str = "S",
        n_robots: int = 4,
        method: str = "cpolicy",
        continuous: bool = False,
        time_limit_s: float = 600.0,
        params: dict[str, ParamValue] | None = None,
        world: dict[str, ParamValue] | None = None,
    ) -> None:
        self.options = {
            "field": field,
            "n_robots": n_robots,
            "others": method,
            "time_limit_s": time_limit_s,
            "params": dict(params or {}),
            "world": dict(world or {}),
        }
        self.method = method
        self.params = AgentParams.from_params(dict(params or {}), method)
        self.continuous = continuous
        self.possible_agents = [agent_name(i) for i in range(n_robots)]
        self.agents: list[str] = []
        self.render_mode = None
        self.run: PausedRun | None = None
        self._rng = np.random.default_rng()
        self._last: dict[str, Obs] = {}

    @functools.cache  # noqa: B019 (PettingZoo wants the same space object per agent)
    def observation_space(self, agent: str) -> spaces.Box:
        low, high = observation_bounds(self.params)
        return spaces.Box(low, high, dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space[Any]:
        if self.continuous:
            return spaces.Box(-1.0, 1.0, (1,), np.float32)
        return spaces.Discrete(self.params.n_actions)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Obs], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        run_seed = seed if seed is not None else int(self._rng.integers(0, DEV_SEEDS))
        request = make_request(run_seed, name="fleet", **self.options)  # type: ignore[arg-type]
        self.run = PausedRun(request, None, self.method)
        self.agents = [agent_name(r) for r in self.run.controlled]
        self._last = {a: np.zeros(self.observation_space(a).shape, np.float32) for a in self.agents}
        pause = self.run.begin()
        obs, _, _, _, infos = self._answer(pause)
        for a in infos:
            infos[a]["seed"] = run_seed
        return obs, infos

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, Obs],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        if self.run is None:
            raise RuntimeError("call reset() first")
        if not self.agents:
            return {}, {}, {}, {}, {}
        given: dict[int, object] = {}
        for d in self.run.pending:
            a = actions[agent_name(d.robot)]
            given[d.robot] = int(a) if not self.continuous else a
        return self._answer(self.run.resume(given))

    def _answer(
        self, pause: Pause
    ) -> tuple[
        dict[str, Obs],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        live = list(self.agents)
        deciding = {agent_name(d.robot): d.observation for d in pause.decisions}
        self._last.update(deciding)
        finished = {agent_name(r) for r in pause.finished}
        timeout = pause.ended is not None and pause.ended.reason == "timeout"
        obs = {a: self._last[a] for a in live}
        rewards = dict.fromkeys(live, 0.0)
        for robot, r in pause.rewards.items():
            if agent_name(robot) in rewards:
                rewards[agent_name(robot)] += r
        truncations = {a: a in finished and timeout for a in live}
        terminations = {a: a in finished and not timeout for a in live}
        assert self.run is not None
        infos = {a: {"deciding": a in deciding, "k": self.run.k} for a in live}
        self.agents = [a for a in live if a not in finished]
        return obs, rewards, terminations, truncations, infos
