"""The ROS-free core of the leader-tracking network: everything one agent computes, and the
graphs it computes on. Nothing here imports rclpy.

Modules
-------
models        the Euler-Lagrange plant models behind one interface (the paper's two-link arm)
plant         the disturbance and the physics integrator
observer      the finite-time distributed observer, eq:dist_observer
controller    the model-independent controller, eq:claw_track_sign and eq:claw_track_sig
follower      one agent's step: observer, controller and plant over one period
native        a URDF agent's period step compiled (C, built on first use), the Python loop's twin
mujoco_plant  MuJoCo as a URDF agent's plant engine (plant: {engine: mujoco})
inbox         the neighbours' samples a lockstep step waits for, and which streams it needs
drivers       lockstep and realtime step drivers behind one interface
journal       the samples and gain changes a restarted agent resumes from
trajectories  the leader's trajectory
graphs        directed graphs and the switching schedule of G_A and G_B
announcer     the topology manager's announcements and operator requests
node_config   every node parameter, once, and the configurations built from them
params        the range and unit of every number a scenario or a parameter holds
"""
