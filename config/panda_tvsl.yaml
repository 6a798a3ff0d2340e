# A real 7-joint arm from its URDF: Franka Emika Panda of example-robot-data (issue 12).
# The seven arm joints are controlled by the discrete TVSL; the two finger joints are not in
# `joints`: arm_sim holds them where they start (as the gripper's own controller would) and the
# controller locks them where measured (Pinocchio's reduced model).
# Limits from the URDF: effort_limits empty (87 N m on joints 1-4, 12 N m on 5-7; arm_sim clamps,
# the controller saturates and counts) and tvsl.v_max empty (2.175 / 2.61 rad/s).
# e(0) = q(0) - q_d = [-0.5, -0.4, -0.4, -0.5, -0.5, -0.4, -0.4] rad, a_max = 1.5 rad/s^2,
# c_f = 2 1/s: peak torques stay well inside the limits (the torque-feasible design is apart).
arm_sim:
  ros__parameters:
    model: example-robot-data/panda_description/urdf/panda.urdf
    sample_time: 0.002
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
             panda_joint7]
    initial_positions: [-0.5, -0.7, -0.4, -2.2, -0.5, 1.3, 0.4, 0.02, 0.02]
    lockstep: true
    publish_clock: true
    duration: 4.0
smc_controller:
  ros__parameters:
    use_sim_time: true  # lockstep: state_timeout counts simulated time, so a slow step never trips it
    law: tvsl_discrete
    model: example-robot-data/panda_description/urdf/panda.urdf
    sample_time: 0.002
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
             panda_joint7]
    target_positions: [0.0, -0.3, 0.0, -1.7, 0.0, 1.7, 0.8]
    tvsl:
      v_max: []
      a_max: [1.5]
      c_f: [2.0]
