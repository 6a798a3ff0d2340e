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
    # Real-time scheduling, as ros2_control_node asks for its loop (README, "Use it on your own
    # robot"): SCHED_FIFO 50 for every thread of the node (its DDS threads included) and the
    # memory locked. Needs an rtprio limit >= 50 and memlock unlimited (limits.conf, or docker
    # --cap-add=sys_nice --ulimit rtprio=99 --ulimit memlock=-1); without them one warning and
    # the node runs on the ordinary scheduler.
    thread_priority: 50
    lock_memory: true
    cpu_affinity: []           # the CPUs the node may run on; empty: any
    # -1: the machine's own CPU idle policy. 0: idle CPUs poll instead of sleeping while the
    # node runs (/dev/cpu_dma_latency, as cyclictest asks; machine-wide, costs power; needs
    # write access to that file): where a sleeping CPU wakes slowly (a VM, deep C-states) it
    # cuts the steps without a fresh command (BENCHMARKS.md, "Real time through DDS").
    cpu_dma_latency: -1
    # The recommended law: the discrete TVSL, declaring the one period of delay of
    # ros2_control's read-update-write (README, "Command delay and model error": paper 000's
    # promises kept one and two periods late, the inertia off by 0.5-2x, with its defaults and
    # the online inertia estimate). It keeps the velocity and acceleration limits by design
    # (tvsl.v_max, tvsl.a_max: set them from the URDF's <limit velocity> and well below).
    # law: tvsl (law (5) as printed, with tvsl.gamma and a boundary layer) needs no record of
    # what was applied, but leaves the model error to its switching gain.
    law: tvsl_discrete
    command_delay: 1           # periods: the answer to the state read in cycle k is written in k + 1
    target_positions: []       # empty: hold the first state after activation; set it live
    tvsl:
      form: inertia
      v_max: [0.5]             # rad/s, every joint (or one value per joint)
      a_max: [1.0]             # rad/s^2
      c_f: [1.0]               # 1/s
      gamma: [0.5]             # N m, law tvsl only: at least the unmodelled torque
      boundary: [0.05]         # rad/s, law tvsl only
    # qos_overrides (commands keep-last 1, reliable by default, matching the effort controller):
    # qos_overrides:
    #   /effort_controller/commands:
    #     publisher:
    #       reliability: reliable
