# A real 7-joint arm from its URDF: UFactory xArm7 of example-robot-data (seven revolute joints,
# no gripper in this URDF, so the in-process loop runs it as the nodes do). Issue 10's delay
# envelope on a URDF arm (studies/delay.py, README "delay-targets-urdf").
# Effort limits from the URDF: effort_limits empty (50, 50, 30, 30, 30, 20, 20 N m; arm_sim clamps,
# the controller saturates and counts).
# e(0) = q(0) - q_d = [-0.5, -0.4, -0.4, -0.5, -0.5, -0.4, -0.4] rad (the Panda scenario's),
# v_max = 0.4 rad/s on the odd joints (their lines are velocity-limited, as paper 000's joint 1),
# the URDF's 3.14 rad/s on the even ones (acceleration-limited, as its joint 2), a_max = 1.5
# rad/s^2, c_f = 2 1/s; the peak torques stay inside the limits.
# d(t) = A cos(w t + phi) as strong as paper 000's relative to a_max: there the worst joint's
# sum_j |D^-1(q0)|_ij A_j is 7.0 rad/s^2 = 1.75 a_max (joint 2). Here A_i = 0.286 / (D^-1(q0))_ii
# (the joint's effective inertia: the wrist's is ~1e-3 of the shoulder's, and its coupling to
# the arm is strong), which gives the same 1.75 a_max on the worst joint (6). Amplitudes of a few
# % of the shoulder's gravity torques put 7-14 a_max on the wrist: no law's target there.
arm_sim:
  ros__parameters:
    model: example-robot-data/xarm_description/urdf/xarm7.urdf
    sample_time: 0.002
    initial_positions: [-0.5, -0.7, -0.4, 0.3, -0.5, 0.7, -0.4]
    disturbance:
      amplitude: [0.034, 0.099, 0.033, 0.071, 0.001, 0.0016, 0.00004]
      frequency: [10.0, 5.0, 10.0, 5.0, 10.0, 5.0, 10.0]
      phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    lockstep: true
    publish_clock: true
    duration: 3.0
smc_controller:
  ros__parameters:
    use_sim_time: true  # lockstep: state_timeout counts simulated time, so a slow step never trips it
    law: tvsl_discrete
    model: example-robot-data/xarm_description/urdf/xarm7.urdf
    sample_time: 0.002
    target_positions: [0.0, -0.3, 0.0, 0.8, 0.0, 1.1, 0.0]
    tvsl:
      v_max: [0.4, 3.14, 0.4, 3.14, 0.4, 3.14, 0.4]
      a_max: [1.5]
      c_f: [2.0]
      gamma: [0.034, 0.099, 0.033, 0.071, 0.001, 0.0016, 0.00004]
