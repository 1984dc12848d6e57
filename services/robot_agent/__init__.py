"""services/robot_agent."""
