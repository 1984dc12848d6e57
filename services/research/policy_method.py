"""A policy as a Track-Out method: ``policy`` and ``cpolicy`` (docs/research_api.md).

A policy is any callable from the observation (``observation.observation``) to an action
(``observation.bias_of``: an Eq. 5 index or a number in [-1, 1]). The run names it by import path
in the run parameters, so every process that hosts a robot (the in-process runner, the robot
agent service over the bus) loads the same one::

    cpt campaign --methods policy,bus --set policy=my_pkg.my_mod:policy
    cpt campaign --methods policy --set policy=my_pkg.bandit:load --set policy_arg=model.npz

``policy_arg``, when set, turns the attribute into a factory: ``policy = attribute(policy_arg)``
(e.g. a loader given a file). Both methods are registered through the entry point group
``cpt_vtf.methods`` (pyproject), like any third-party method.

- ``policy``: reads no database; the Eq. 6 part of its observation is zero.
- ``cpolicy``: the shared setting. It reads the run's shared database for its observation and,
  after a success, stores the Track-Out as a VT with Q = r = lambda - T_L (the reward of Eq. 2,
  as VTF's random branch stores it), so the robots' trails tell each other where re-contact came
  quickly.
The heading is held for the whole Track-Out: theta = psi_L + pi + beta (design §3.4).
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from typing import ClassVar

from protocol.methods import Family
from services.research.observation import Obs, bias_of, observation
from services.robot_agent import vtf
from services.robot_agent.behaviours import Ending as Outcome
from services.robot_agent.methods.base import Ending, MethodSetup, Reads, Situation, TrackOutMethod
from services.robot_agent.params import ParamError
from services.vt_store.types import Insert, NearQuery, WriteBatch, vt_id

Policy = Callable[[Obs], object]


@functools.cache
def load_policy(ref: str, arg: str = "") -> Policy:
    """The policy ``package.module:attribute`` names (called with ``arg`` when it is set). Cached:
    the robots of a process share one instance, so a policy must not keep per-robot state."""
    module_name, sep, attr = ref.partition(":")
    if not sep or not module_name or not attr:
        raise ParamError(f"policy {ref!r} is not an import path 'package.module:attribute'")
    try:
        obj: object = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ParamError(f"policy {ref!r} cannot be loaded: {exc}") from None
    if arg:
        if not callable(obj):
            raise ParamError(f"policy {ref!r} with policy_arg is not a factory: {obj!r}")
        obj = obj(arg)
    if not callable(obj):
        raise ParamError(f"policy {ref!r} is not callable: {obj!r}")
    return obj


def reward(outcome: Outcome, t_l_reached: int, lambda_cycles: int) -> float:
    """Eq. 2: r = lambda - T_L on re-contact, 0 otherwise (paper Section 3.1)."""
    return float(lambda_cycles - t_l_reached) if outcome == "success" else 0.0


class PolicyMethod(TrackOutMethod):
    """The Track-Out bias from a policy callable; learns nothing at run time."""

    family: ClassVar[Family] = Family()

    def __init__(self, setup: MethodSetup) -> None:
        super().__init__(setup)
        p = self.params
        self.policy: Policy | None = load_policy(p.policy, p.policy_arg) if p.policy else None
        self.bias_rad = 0.0
        self.heading_rad = 0.0
        self.start_xy = (0.0, 0.0)
        self.n_nearby = 0
        self.last_observation: Obs | None = None  # the decision's (tests compare the wirings)

    # -- what the policy sees ---------------------------------------------------------------
    def near_query(self, s: Situation) -> NearQuery:
        return NearQuery(s.x, s.y, self.params.d_th_m)

    def reads_at_start(self, s: Situation) -> list[NearQuery]:
        return [self.near_query(s)] if self.family.learns else []

    def observe(self, s: Situation, reads: Reads) -> Obs:
        near = reads[self.near_query(s)] if self.family.learns else None
        return observation(s, self.params, near)

    def decide(self, obs: Obs) -> object:
        if self.policy is None:
            raise ParamError(
                f"method {self.params.method!r} needs the run parameter policy=module:attribute"
            )
        return self.policy(obs)

    # -- the Track-Out ----------------------------------------------------------------------
    def start(self, s: Situation, reads: Reads) -> None:
        obs = self.observe(s, reads)
        self.last_observation = obs
        self.n_nearby = int(obs[-1])  # VTs within d_th (the observation's last entry)
        self.bias_rad = bias_of(self.decide(obs), self.params)
        self.heading_rad = vtf.heading(s.psi_l, self.bias_rad)
        self.start_xy = (s.x, s.y)

    def heading(self, s: Situation) -> float | None:
        return self.heading_rad

    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        stored = self.family.learns and outcome == "success"
        writes = None
        if stored:
            q = reward(outcome, t_l_reached, self.params.lambda_cycles)
            setup = self.setup
            ins = Insert(vt_id(s.k, setup.robot, setup.actor), *self.start_xy, s.x, s.y, q)
            writes = WriteBatch(k=s.k, actor=setup.actor, inserts=[ins], deltas=[])
        return Ending(
            bias_rad=self.bias_rad,
            branch="fixed",
            n_nearby=self.n_nearby,
            stored=stored,
            writes=writes,
        )


class SharedPolicyMethod(PolicyMethod):
    """``cpolicy``: a policy over the run's shared database (the cVTF setting)."""

    family: ClassVar[Family] = Family(learns=True, shares_db=True)
