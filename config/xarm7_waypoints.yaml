# UFactory xArm7 (config/xarm7_tvsl.yaml's plant, limits and gains) under the discrete TVSL,
# driven through three waypoints: `tvsl_demo xarm7_waypoints` sends the trajectory of the
# tvsl_demo section on smc_controller/joint_trajectory. The tvsl laws are set-point laws with
# their own ITAE-optimal timing: each point is a set-point motion of paper 000 section 3, started
# where the segment towards it starts (0, 1.5 and 3 s), through the moving state when the
# previous one has not converged (README, "Trajectories"); itae_report reports each motion.
# The waypoints go on in one direction per joint: a start while still moving towards the last
# waypoint then has a section-3 motion through it (core/design/moving_start.py); one moving away from
# the new waypoint has none and starts from the design at rest, reversing the arm faster than
# a_max (measured with a waypoint back: up to 3.8 rad/s^2 against 1.5).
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
    duration: 6.0
smc_controller:
  ros__parameters:
    use_sim_time: true  # lockstep: state_timeout counts simulated time, so a slow step never trips it
    law: tvsl_discrete
    model: example-robot-data/xarm_description/urdf/xarm7.urdf
    sample_time: 0.002
    reference:
      type: setpoint  # no target_positions: hold where the arm is until the trajectory
    tvsl:
      v_max: [0.4, 3.14, 0.4, 3.14, 0.4, 3.14, 0.4]
      a_max: [1.5]
      c_f: [2.0]
      gamma: [0.034, 0.099, 0.033, 0.071, 0.001, 0.0016, 0.00004]
tvsl_demo:
  ros__parameters:
    trajectories: [waypoints]
    waypoints:
      joint_names: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]
      time_from_start: [1.5, 3.0, 4.5]
      positions: [0.0, -0.3, 0.0, 0.8, 0.0, 1.1, 0.0,
                  0.3, -0.1, 0.2, 1.0, 0.2, 1.3, 0.2,
                  0.5, 0.1, 0.4, 1.2, 0.4, 1.5, 0.4]
