# As three_hosts.yaml, but discovery through a Fast DDS discovery server on "control" instead of
# multicast (what ROS 2 users deploy where multicast is not available): every node gets
# ROS_DISCOVERY_SERVER pointing at it.
name: discovery_server
hosts:
  control:
    nodes: [leader, topology_manager, recorder]
agent_hosts:
  count: 2
discovery:
  server: control
