"""MCAP bags in rosbag2's layout, without ROS: :mod:`el_bag.bag` writes, reads and recovers them,
:mod:`el_bag.definitions` gives the message definitions rosbag2 stores with each schema."""
