"""The research API: the Track-Out problem as Gymnasium and PettingZoo environments, and trained
policies as Track-Out methods (docs/research_api.md).

Importing this package registers, when Gymnasium is installed (extra ``research``):

- ``cpt_vtf/TrackOut-v0``: one step per Track-Out decision of one robot (``TrackOutEnv``);
- ``cpt_vtf/TrackOutCycle-v0``: one step per cycle of its Track-Outs (``TrackOutCycleEnv``).

``gymnasium.make("services.research:cpt_vtf/TrackOut-v0")`` imports it on the way. The PettingZoo
parallel environment of the whole fleet is ``services.research.fleet_env.FleetEnv``.
"""

from __future__ import annotations

NAMESPACE = "cpt_vtf"
TRACKOUT_ID = f"{NAMESPACE}/TrackOut-v0"
TRACKOUT_CYCLE_ID = f"{NAMESPACE}/TrackOutCycle-v0"


def register_envs() -> None:
    """Register the Gymnasium environments (idempotent; a no-op without Gymnasium)."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # the policy methods need no Gymnasium (robot agent processes)
        return
    for env_id, entry in (
        (TRACKOUT_ID, "services.research.trackout_env:TrackOutEnv"),
        (TRACKOUT_CYCLE_ID, "services.research.trackout_env:TrackOutCycleEnv"),
    ):
        if env_id not in registry:
            register(id=env_id, entry_point=entry, disable_env_checker=False)


register_envs()
