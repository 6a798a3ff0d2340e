# smc_controller on a real ros2_control arm (JointGroupEffortController + joint_state_broadcaster).
# Not a scenario: there is no arm_sim here. Copy this file, replace every REPLACE, then
#   ros2 run tvsl_control smc_controller --ros-args --params-file my_robot.yaml
#   ros2 lifecycle set /smc_controller configure   # loads the URDF, checks the law
#   ros2 lifecycle set /smc_controller activate    # once the effort controller is active
# See README, "Use it on your own robot".
smc_controller:
  ros__parameters:
    use_sim_time: false        # the robot's wall clock: state_timeout must count real time
    autostart: false           # brought up with ~/change_state, as ros2_control controllers are
    # REPLACE: the absolute path of your robot's URDF (xacro already expanded). As shipped this
    # placeholder does not exist, so configure fails with "model: ..." instead of driving a
    # robot with someone else's model.
    model: /REPLACE/with/your_robot.urdf
    joints: []                 # REPLACE (optional): the command's joint order; empty: the URDF's
    sample_time: 0.002         # REPLACE: the controller_manager's update period (1 / update_rate)
    # REPLACE: per joint, at or below the URDF's <limit effort> and the drive's continuous torque
    # (empty: see the README's parameter reference)
    effort_limits: []
    stop_action: hold          # on deactivate, shutdown and state timeout: G^(q) at the last q
    state_timeout: 25          # periods (50 ms at 500 Hz) without joint_states -> stop_action
    applied_effort: commands   # joint_state_broadcaster's effort is measured, not the held torque
    # The recommended law: paper 000's law (5) as printed, with a boundary layer. It keeps the
    # velocity and acceleration limits by design (tvsl.v_max, tvsl.a_max: set them from the
    # URDF's <limit velocity> and well below), and stays stable with the one period of delay
    # of read-update-write (NOTES: the discrete TVSL as built diverged there); the boundary
    # layer removes the switching that would chatter the drives.
    law: tvsl
    target_positions: []       # empty: hold the first state after activation; set it live
    tvsl:
      form: inertia
      v_max: [0.5]             # rad/s, every joint (or one value per joint)
      a_max: [1.0]             # rad/s^2
      c_f: [1.0]               # 1/s
      gamma: [0.5]             # N m: at least the unmodelled torque (payload, friction error)
      boundary: [0.05]         # rad/s
    # qos_overrides (commands keep-last 1, reliable by default, matching the effort controller):
    # qos_overrides:
    #   /effort_controller/commands:
    #     publisher:
    #       reliability: reliable
