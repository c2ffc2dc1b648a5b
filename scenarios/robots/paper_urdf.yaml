# paper.yaml with each arm of Table I as a URDF (urdf/, written by el_core.models.two_link.two_link_urdf)
# and simulated through pinocchio: the same dynamics, another model (docs/models.md, "Equivalence").
name: paper_urdf
description: Five two-link arms track the paper's leader on switching G_A, G_B; G_B is empty for t in [10, 20).
duration_s: 40.0
communication_period_s: 0.001    # h: sample, send, observer step
physics_step_s: 0.0001           # 0.1 ms: the closed loop is stiff (docs/experiment.md, "Time")
gravity: 9.81
controller: {mu: 1.5, eta: 16.0, beta: 25.0, epsilon: null}   # eq. (15), eq:claw_track_sign
observer: {omega1: 1.0, omega2: 5.0}
leader: {type: paper}
agents:   # Table I of the paper (tab:agent_param); disturbance zeta_i = [sin(0.1 i t), cos(0.1 i t)]
  - {id: 1, model: {urdf: urdf/table1_agent1.urdf}, q0: [0.1, 0.9], dq0: [-0.5, -0.6], disturbance: paper}
  - {id: 2, model: {urdf: urdf/table1_agent2.urdf}, q0: [-0.4, 0.9], dq0: [0.1, -1.4], disturbance: paper}
  - {id: 3, model: {urdf: urdf/table1_agent3.urdf}, q0: [0.9, -1.2], dq0: [0.3, 0.6], disturbance: paper}
  - {id: 4, model: {urdf: urdf/table1_agent4.urdf}, q0: [-2.0, -2.0], dq0: [-1.0, 0.2], disturbance: paper}
  - {id: 5, model: {urdf: urdf/table1_agent5.urdf}, q0: [0.3, 1.5], dq0: [1.0, 1.2], disturbance: paper}
graphs:   # edge [j, i]: agent i receives from agent j; node 0 is the leader
  weight: 5.0
  sensing:    # G_A,1 .. G_A,3
    - [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]
    - [[0, 2], [2, 1], [1, 3], [2, 4], [4, 5], [5, 3]]
    - [[0, 1], [0, 4], [1, 2], [4, 3], [3, 5], [2, 5]]
  estimate:   # G_B,1 .. G_B,3
    - [[0, 1], [1, 3], [3, 2], [2, 5], [5, 4]]
    - [[0, 2], [2, 3], [3, 1], [1, 4], [4, 5]]
    - [[0, 1], [0, 4], [4, 5], [5, 3], [1, 2]]
switching: {period_s: 1.0, order: [1, 2, 3], start_s: 0.0}   # sigma(t) = 1 + (floor(t) mod 3)
outages:
  - {graph: estimate, start_s: 10.0, end_s: 20.0}
expect_claims: [1, 2, 3]
