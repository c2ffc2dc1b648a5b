# Every agent on its own host; every agent's link delays each packet 5 ms +- 2 ms and drops 5 %,
# in each direction (a sample from one agent to another crosses two such links).
#   scripts/el run paper --deploy deployments/lossy.yaml
name: lossy
hosts:
  control:
    nodes: [leader, topology_manager, recorder]
agent_hosts:
  count: each
  link: {delay_ms: 5, jitter_ms: 2, loss_percent: 5}
discovery: multicast
seed: 1
