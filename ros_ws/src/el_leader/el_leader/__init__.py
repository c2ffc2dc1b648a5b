"""The leader: reference trajectories and the node that publishes them."""
