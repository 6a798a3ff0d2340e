# Paper 001's SCARA under DTSMC (config/paper001_dtsmc.yaml's plant, law and gains) driven by
# trajectories instead of the sinusoid: `tvsl_demo scara_trajectories` sends the three of the
# tvsl_demo section on smc_controller/joint_trajectory, one after another (each stamped where the
# previous one ends: cli/demo_planner.py), as a planner would; the controller tracks each
# spline from the reference state where the previous one ends (README, "Trajectories"), and
# itae_report gives each one's rms and peak tracking error per joint.
# reach: cubic (velocities given), sweep: quintic (and accelerations), home: linear (positions
# only: dq_d jumps at the points, as joint_trajectory_controller's linear segments).
arm_sim:
  ros__parameters:
    model: scara_3dof
    sample_time: 0.002
    initial_positions: [0.3, -0.3, 0.1]
    disturbance:
      amplitude: [0.2, 0.2, 0.2]
      frequency: [3.0, 3.0, 3.0]
      phase: [-1.5707963267948966, -1.5707963267948966, -1.5707963267948966]
    lockstep: true
    publish_clock: true
    duration: 4.0
smc_controller:
  ros__parameters:
    use_sim_time: true  # lockstep: state_timeout counts simulated time, so a slow step never trips it
    law: dtsmc
    model: scara_3dof
    sample_time: 0.002
    model_scale:
      inertia: 0.95
      coriolis: 0.8
      gravity: 0.9
      friction: 0.95
    reference:
      type: setpoint  # no target_positions: hold where the arm is until the first trajectory
    dsmc:
      lambda: [3.0, 3.0, 3.0]
      h: [2.0, 2.0, 2.0]
      delta_a: [5.0, 6.0, 5.0]
      delta_d: [1.0, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 1.0]
      p: 0.6
      boundary: [0.0, 0.0, 0.0]
tvsl_demo:
  ros__parameters:
    trajectories: [reach, sweep, home]
    reach:
      joint_names: [joint1, joint2, joint3]
      time_from_start: [0.6, 1.2]
      positions: [0.6, 0.0, 0.15, 0.9, -0.4, 0.05]
      velocities: [0.6, 0.4, 0.05, 0.0, 0.0, 0.0]
    sweep:
      joint_names: [joint3, joint1, joint2]  # any order: mapped by name
      time_from_start: [0.6, 1.2]
      positions: [0.12, 0.5, 0.2, 0.2, 0.0, 0.5]
      velocities: [0.0, -0.8, 0.6, 0.0, 0.0, 0.0]
      accelerations: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    home:
      joint_names: [joint1, joint2, joint3]
      time_from_start: [0.6, 1.2]
      positions: [0.2, 0.0, 0.15, 0.3, -0.3, 0.1]
