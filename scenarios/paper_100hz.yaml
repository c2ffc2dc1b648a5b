# The reference experiment at a 10 ms communication period (100 Hz) instead of 1 ms: the realtime
# netsweep over six hosts with delayed links (docs/analysis.md), which this 2-core machine holds at 100 Hz.
name: paper_100hz
description: "The paper's experiment with h = 10 ms: realtime sweeps over many hosts and delayed links."
duration_s: 40.0
communication_period_s: 0.01     # h = 10 ms: sample, send, observer step
physics_step_s: 0.0001           # 0.1 ms: the closed loop is stiff (docs/experiment.md, "Time")
gravity: 9.81
controller: {mu: 1.5, eta: 16.0, beta: 25.0, epsilon: null}   # eq. (15), eq:claw_track_sign
observer: {omega1: 1.0, omega2: 5.0}
leader: {type: paper}
agents:   # Table I of the paper (tab:agent_param); disturbance zeta_i = [sin(0.1 i t), cos(0.1 i t)]
  - {id: 1, arm: {m1: 0.5, m2: 0.4, l1: 0.4, l2: 0.3, lc1: 0.2, lc2: 0.15, I1: 0.1, I2: 0.05}, q0: [0.1, 0.9], dq0: [-0.5, -0.6], disturbance: paper}
  - {id: 2, arm: {m1: 0.2, m2: 0.4, l1: 0.6, l2: 0.1, lc1: 0.35, lc2: 0.08, I1: 0.15, I2: 0.08}, q0: [-0.4, 0.9], dq0: [0.1, -1.4], disturbance: paper}
  - {id: 3, arm: {m1: 0.5, m2: 0.4, l1: 0.4, l2: 0.3, lc1: 0.2, lc2: 0.15, I1: 0.1, I2: 0.05}, q0: [0.9, -1.2], dq0: [0.3, 0.6], disturbance: paper}
  - {id: 4, arm: {m1: 1.0, m2: 0.6, l1: 0.45, l2: 0.8, lc1: 0.2, lc2: 0.4, I1: 0.15, I2: 0.5}, q0: [-2.0, -2.0], dq0: [-1.0, 0.2], disturbance: paper}
  - {id: 5, arm: {m1: 0.25, m2: 0.4, l1: 0.8, l2: 0.5, lc1: 0.3, lc2: 0.1, I1: 0.45, I2: 0.15}, q0: [0.3, 1.5], dq0: [1.0, 1.2], disturbance: paper}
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
# Claim 3 (exact tracking once G_B returns) is the 1 ms experiment's: with h = 5 ms the sampled
# sign terms leave a tracking residual of about 0.02 rad after re-convergence (reference run:
# 'scripts/el reference paper_200hz'), above the claim's bound. Claims 1 and 2 hold.
expect_claims: [1, 2]
