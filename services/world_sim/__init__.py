"""services/world_sim."""
