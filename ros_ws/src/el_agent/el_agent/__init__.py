"""The follower agent's node: ROS parameters, topics and timers around el_core's follower step."""
