"""Research API throughput: decisions per second of the environments, single and vectorised.

    .venv/bin/python bench/research_throughput.py                 # about 3 min on a busy 2-core box
    .venv/bin/python bench/research_throughput.py --decisions 60  # quicker, noisier

A decision is one step of TrackOut-v0 (a Track-Out start of robot 0), of TrackOutCycle-v0 (one
cycle of a Track-Out) or, for the PettingZoo fleet, one robot deciding in a step. Between
decisions the whole run goes on (the world's plume, wind and robots, the other agents), which is
where the time goes. Random actions on development seeds from 0; vectorised: Gymnasium's
SyncVectorEnv and AsyncVectorEnv (one process per environment) with ``--envs`` copies, each
step counted as ``envs`` decisions (the autoreset steps, one per episode, included).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from services.research import TRACKOUT_CYCLE_ID, TRACKOUT_ID
from services.research.fleet_env import FleetEnv


def single(env_id: str, decisions: int, **kw: object) -> float:
    env = gym.make(env_id, **kw)
    env.action_space.seed(0)
    seed, n = 0, 0
    t0 = time.perf_counter()
    env.reset(seed=seed)
    while n < decisions:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        n += 1
        if term or trunc:
            seed += 1
            env.reset(seed=seed)
    return n / (time.perf_counter() - t0)


def vectorised(kind: str, env_id: str, envs: int, decisions: int, **kw: object) -> float:
    make: Callable[[], gym.Env] = lambda: gym.make(env_id, **kw)  # noqa: E731
    cls = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
    venv = cls([make for _ in range(envs)])
    venv.action_space.seed(0)
    t0 = time.perf_counter()
    venv.reset(seed=0)
    steps = 0
    while steps * envs < decisions:
        venv.step(venv.action_space.sample())
        steps += 1
    rate = steps * envs / (time.perf_counter() - t0)
    venv.close()
    return rate


def fleet(decisions: int, n_robots: int) -> float:
    env = FleetEnv(n_robots=n_robots)
    rng = np.random.default_rng(0)
    seed, n = 0, 0
    t0 = time.perf_counter()
    _, infos = env.reset(seed=seed)
    while n < decisions:
        if not env.agents:
            seed += 1
            _, infos = env.reset(seed=seed)
        n += sum(1 for a in env.agents if infos[a]["deciding"])
        _, _, _, _, infos = env.step({a: int(rng.integers(0, 8)) for a in env.agents})
    return n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--decisions", type=int, default=120, help="per measurement")
    p.add_argument("--envs", type=int, default=2, help="copies in a vector env")
    args = p.parse_args()
    n = args.decisions
    rows = [
        ("TrackOut-v0, 4 robots", single(TRACKOUT_ID, n)),
        ("TrackOut-v0, 1 robot", single(TRACKOUT_ID, n, n_robots=1)),
        ("TrackOutCycle-v0, 4 robots", single(TRACKOUT_CYCLE_ID, n)),
        (f"TrackOut-v0 x{args.envs} SyncVectorEnv", vectorised("sync", TRACKOUT_ID, args.envs, n)),
        (
            f"TrackOut-v0 x{args.envs} AsyncVectorEnv",
            vectorised("async", TRACKOUT_ID, args.envs, n),
        ),
        ("FleetEnv (PettingZoo), 4 robots", fleet(n, 4)),
    ]
    print(f"| environment (field S, random actions, {n} decisions each) | decisions/s |")
    print("|---|---|")
    for name, rate in rows:
        print(f"| {name} | {rate:.1f} |")


if __name__ == "__main__":
    main()
