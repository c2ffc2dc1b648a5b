# Five 6-joint industrial arms of three sizes, two of them carrying payloads the controller is not
# told of, track one leader on the paper's switching graphs with the paper's G_B outage.
# Gains by `scripts/el gains --design --within-limits`: mu = 0.0605, eta = 2370, beta = 14, omega2 = 5:
# beta is half the smallest joint rating, eta holds the heaviest arm's gravity at 0.01 rad, mu lets a
# 50 us physics step resolve the damping (6.68e-05 s time constant). The actuators saturate at their
# URDF ratings (<limit effort>), in transients.
name: ur_team
description: UR3, UR5, UR10 and two UR5s with unknown payloads track a 6-joint leader; G_B is empty for t in [10, 20).
duration_s: 40.0
communication_period_s: 0.001
physics_step_s: 5.0e-05
gravity: 9.81
controller: {mu: 0.0605, eta: 2370, beta: 14, epsilon: null}
observer: {omega1: 1.0, omega2: 5.0}
leader:
  type: paper
  offset: [0.0, -1.2, 1.2, -1.57, -1.57, 0.0]
agents:
- id: 1
  model: {robot: ur3}
  q0: [0.1, -0.3, 2.1, -1.0, -1.2, 0.9]
  dq0: [-0.5, -0.6, 0.1, 0.0, 0.3, -0.2]
- id: 2
  model: {robot: ur5}
  q0: [-0.4, -0.3, 0.4, -2.0, -1.9, -0.5]
  dq0: [0.1, -1.4, 0.2, 0.5, 0.0, 0.0]
- id: 3
  model: {robot: ur10}
  q0: [0.9, -2.4, 1.0, -1.2, -1.0, 0.3]
  dq0: [0.3, 0.6, -0.3, 0.0, 0.2, 0.4]
- id: 4
  model:
    robot: ur5
    payload:
      mass_kg: 2.0
      xyz: [0.0, 0.0, 0.05]
  q0: [-1.0, -0.5, 1.9, -1.0, -1.0, -0.8]
  dq0: [-1.0, 0.2, 0.0, 0.3, 0.0, 0.0]
- id: 5
  model:
    robot: ur5
    payload:
      mass_kg: 5.0
      xyz: [0.0, 0.0, 0.1]
  q0: [0.3, -1.9, 0.8, -2.2, -2.0, 0.5]
  dq0: [1.0, 1.2, 0.0, 0.0, -0.5, 0.0]
graphs:
  weight: 5.0
  sensing:
  - - [0, 1]
    - [1, 2]
    - [2, 3]
    - [3, 4]
    - [4, 5]
  - - [0, 2]
    - [2, 1]
    - [1, 3]
    - [2, 4]
    - [4, 5]
    - [5, 3]
  - - [0, 1]
    - [0, 4]
    - [1, 2]
    - [4, 3]
    - [3, 5]
    - [2, 5]
  estimate:
  - - [0, 1]
    - [1, 3]
    - [3, 2]
    - [2, 5]
    - [5, 4]
  - - [0, 2]
    - [2, 3]
    - [3, 1]
    - [1, 4]
    - [4, 5]
  - - [0, 1]
    - [0, 4]
    - [4, 5]
    - [5, 3]
    - [1, 2]
switching:
  period_s: 1.0
  order: [1, 2, 3]
  start_s: 0.0
outages:
- {graph: estimate, start_s: 10.0, end_s: 20.0}
expect_claims: [1, 2, 3]
