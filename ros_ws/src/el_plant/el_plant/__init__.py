"""A plant node: one agent's arm in its own process, on ros2_control's topics (el_core.outside_plant)."""
