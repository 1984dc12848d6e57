"""The Track-Out method interface: what a method sees, what it answers (docs/robot_agent.md).

The agent owns perception, the behaviour machine, casting and the potential field; a method owns
one thing, the heading during a Track-Out, and what it learns from one. One instance per robot and
run (``__init__(setup)``), so a method keeps its own per-robot state on ``self``. Per Track-Out:

    reads_at_start(s)          -> near-queries the store must answer before ``start``  (pure)
    start(s, reads)            -> plan the Track-Out (keep the plan on self)
    heading(s)                 -> each cycle of it: the heading to drive, or None to stand still
    reads_at_end(s)            -> near-queries for ``end`` on success / failure             (pure)
    end(s, outcome, t_l, reads) -> Ending: the record's method fields and the store writes

``reads_*`` must not change state: the agent asks them once to tell the wiring what to read (the
store answers between cycles, in lock-step) and again when it steps. The answers are the store's
snapshot before this cycle; the writes of ``end`` are applied after it (visible from k + 1).
A method that reads or writes the store declares ``family = Family(learns=True, ...)``;
``shares_db`` picks the run's shared database rather than a private one per robot.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np

from protocol.messages import ParamValue
from protocol.methods import Family
from services.robot_agent.behaviours import Ending as Outcome
from services.vt_store.types import VT, NearQuery, WriteBatch

if TYPE_CHECKING:
    # Typing only: the method registry that params.py looks up imports this module.
    from services.robot_agent.params import AgentParams

RecordBranch = Literal["greedy", "explore", "random", "fixed", "stay"]
Reads = Mapping[NearQuery, list[VT]]


@dataclass(frozen=True, slots=True)
class MethodSetup:
    """Given once per robot and run."""

    run: str
    robot: int
    actor: str  # the robot's writer name in the store ("r<robot>")
    params: AgentParams
    rng: np.random.Generator  # the robot's generator (services/seeding.py): draw only from it
    # No source position: a method sees only what a real robot senses (docs/deploy.md's threat model; the agent's
    # own "at the source" test is not a method's business).


@dataclass(frozen=True, slots=True)
class Situation:
    """The agent's context in one cycle, as a method sees it (positions in m, angles in rad)."""

    k: int  # cycle
    x: float  # own pose now
    y: float
    theta: float
    psi: float  # direction of the averaged absolute wind now (downwind)
    wind_u_m_s: float  # the averaged absolute wind now
    wind_v_m_s: float
    x_l: float  # where the plume was last detected
    y_l: float
    psi_l: float  # psi at that detection (the Track-Out's reference, design §3.4)
    wind_l_u_m_s: float  # the averaged absolute wind at that detection
    wind_l_v_m_s: float
    t_l: int  # cycles since that detection (T_L); times cycle_s for seconds
    detections: tuple[int, ...]  # cycles of the latest detections, oldest first (at most 64)


@dataclass(frozen=True, slots=True)
class Ending:
    """What a method adds to the Track-Out's record, and the batch the store must apply."""

    bias_rad: float
    branch: RecordBranch
    n_nearby: int = 0
    q_chosen: float = 0.0
    sign_flips: int = 0
    stored: bool = False  # a new VT was written
    writes: WriteBatch | None = None


class TrackOutMethod(ABC):
    """One robot's Track-Out strategy. Subclasses set ``family``; a plug-in registers its class
    under the entry point group ``cpt_vtf.methods`` (protocol.methods)."""

    family: ClassVar[Family]
    # Run parameters (wire names) this method sets unless the request does (vtf+: min_nearby 1).
    param_defaults: ClassVar[Mapping[str, ParamValue]] = {}

    def __init__(self, setup: MethodSetup) -> None:
        self.setup = setup
        self.params = setup.params

    def reads_at_start(self, s: Situation) -> list[NearQuery]:
        return []

    @abstractmethod
    def start(self, s: Situation, reads: Reads) -> None:
        """A Track-Out starts at s (T_L = 3): plan it."""

    @abstractmethod
    def heading(self, s: Situation) -> float | None:
        """Every cycle of the Track-Out (its first included): the heading, or None to stand."""

    def reads_at_end(self, s: Situation) -> list[NearQuery]:
        return []

    @abstractmethod
    def end(self, s: Situation, outcome: Outcome, t_l_reached: int, reads: Reads) -> Ending:
        """The Track-Out ended at s. ``reads`` answers ``reads_at_end`` except for a "cut" one
        (the run or the home behaviour ended it), which gets no reads and should write nothing."""
