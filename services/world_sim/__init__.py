"""The world simulator (design §4): the lab, its air, the plume, the robots' sensors and bodies.

Public: ``World`` (the pure core, docs/contracts.md), ``WorldParams`` (every world parameter by
name, with units), ``layout_for_field``. The Zenoh service is ``python -m services.world_sim``.
"""

from services.world_sim.layout import Layout, layout_for_field
from services.world_sim.params import WorldParams
from services.world_sim.world import World

__all__ = ["Layout", "World", "WorldParams", "layout_for_field"]
