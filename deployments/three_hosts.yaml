# Three hosts on one bridge: the leader, the topology manager and the recorder on "control",
# the five agents on two arm hosts. No impairment: the links are plain veths.
#   scripts/el run paper --deploy deployments/three_hosts.yaml
name: three_hosts
hosts:
  control:
    nodes: [leader, topology_manager, recorder]
  arms_a:
    nodes: [agent_1, agent_2]
  arms_b:
    nodes: [agent_3, agent_4, agent_5]
discovery: multicast
