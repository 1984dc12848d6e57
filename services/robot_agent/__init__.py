"""The robot agent (SPEC 3): detection, wind estimate, behaviours, potential field, Track-Out methods.

Public: ``Agent`` (the pure per-robot core), ``AgentStep``, ``AgentParams`` and ``ParamError``.
The Zenoh shell is ``services.robot_agent.service`` (``python -m services.robot_agent``).
"""

from services.robot_agent.agent import Agent, AgentStep
from services.robot_agent.params import AgentParams, ParamError

__all__ = ["Agent", "AgentParams", "AgentStep", "ParamError"]
