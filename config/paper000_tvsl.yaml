# Paper 000 (Bartoszewicz & Zuk), section 4: planar 2-DOF arm (eq. 24), TVSL law (5).
# e(0) = [pi, pi/3] rad, q_d = [pi/4, pi/7] rad, so q(0) = q_d + e(0).
# d(t) = [0.3 cos(10 t), 0.4 cos(5 t)] N m, gamma = diag(0.3, 0.4) N m,
# v_max = 2 rad/s, a_max = 4 rad/s^2, c_f = [1, 2] 1/s (implied by the paper's t_f = c_f / A).
arm_sim:
  ros__parameters:
    model: planar_2dof
    sample_time: 0.002
    initial_positions: [3.9269908169872414, 1.4959965017094252]
    disturbance:
      amplitude: [0.3, 0.4]
      frequency: [10.0, 5.0]
      phase: [0.0, 0.0]
    lockstep: true
    publish_clock: true
    duration: 6.0
smc_controller:
  ros__parameters:
    use_sim_time: true  # lockstep: state_timeout counts simulated time, so a slow step never trips it
    law: tvsl
    model: planar_2dof
    sample_time: 0.002
    target_positions: [0.7853981633974483, 0.4487989505128276]
    tvsl:
      v_max: [2.0, 2.0]
      a_max: [4.0, 4.0]
      c_f: [1.0, 2.0]
      gamma: [0.3, 0.4]
      form: inertia
