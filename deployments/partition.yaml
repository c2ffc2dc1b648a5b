# Three hosts; the host of agents 1 and 2 is cut off for 1 s of wall time at t = 1 s.
# In lockstep the run pauses while the partition holds and then goes on exactly as before;
# in realtime the other agents lose those neighbours for that second.
name: partition
hosts:
  control:
    nodes: [leader, topology_manager, recorder]
  arms_a:
    nodes: [agent_1, agent_2]
  arms_b:
    nodes: [agent_3, agent_4, agent_5]
events:
  - {at_s: 1.0, partition: arms_a, for_s: 1.0}
