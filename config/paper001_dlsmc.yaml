# Paper 001 (Majidabad & Shandiz), section 5: SCARA (eq. 48, consistent form: README, "The SCARA model used") with the
# friction of eq. 49 (viscous 12, Coulomb 0.2: the model's own), d(t) = 0.2 sin(3 t) (eq. 50),
# estimates D^ = 0.95 D, C^ = 0.8 C, G^ = 0.9 G, F^ = 0.95 F, T = 0.002 s, h = 2, lambda = 3,
# delta_A = diag(5, 6, 5), delta_D of eq. 51.
# The paper does not print its references; this package tracks
# q_d,i(t) = amplitude_i sin(t) with amplitude = [1.0 rad, 1.0 rad, 0.2 m], from q(0) = [0.3, -0.3, 0.1].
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
    duration: 10.0
smc_controller:
  ros__parameters:
    use_sim_time: true  # lockstep: state_timeout counts simulated time, so a slow step never trips it
    law: dlsmc
    model: scara_3dof
    sample_time: 0.002
    model_scale:
      inertia: 0.95
      coriolis: 0.8
      gravity: 0.9
      friction: 0.95
    reference:
      type: sinusoid
      offset: [0.0, 0.0, 0.0]
      amplitude: [1.0, 1.0, 0.2]
      frequency: [1.0, 1.0, 1.0]
      phase: [0.0, 0.0, 0.0]
    dsmc:
      lambda: [3.0, 3.0, 3.0]
      h: [2.0, 2.0, 2.0]
      delta_a: [5.0, 6.0, 5.0]
      delta_d: [1.0, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 1.0]
      boundary: [0.0, 0.0, 0.0]
