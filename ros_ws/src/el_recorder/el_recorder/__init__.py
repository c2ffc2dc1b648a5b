"""Records every message of a run to an MCAP bag in rosbag2 layout."""
