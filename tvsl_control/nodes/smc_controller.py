"""smc_controller: the TVSL (paper 000, as printed or discrete), DLSMC or DTSMC law as a ROS node.

Topics (relative names, so ``__ns`` moves them; ``~/`` names resolve to ``smc_controller/...``):

``joint_states`` (sensor_msgs/JointState, subscribed)
    Mapped by ``name`` into the order of the ``joints`` parameter (default: the model's joint
    names), never by index. Dropped (counted, warned at most once per 2 s): NaN/inf, position or
    velocity arrays whose length differs from ``name``, missing joints, duplicate names, and a
    stamp older than the last answered one (unless states were stale, see ``state_timeout``:
    then it is a restarted plant and starts a new motion). A stamp equal to the last answered
    one (a lockstep re-send) is dropped silently, but counted. Joints of the model beyond
    ``joints`` (joint_state_broadcaster publishes every joint of the robot, e.g. a gripper) are
    locked where measured (core/dynamics/joint_view.py: the reduced model, rebuilt past 1e-3 rad | m);
    other names are ignored; a missing joint of ``joints`` drops the state. A continuous
    joint's position may come wrapped or unwrapped: its error is taken the short way round. Non-finite ``effort`` is not a reason to drop (the law then
    takes its own last torque as the applied one). The controller's time t is
    ``header.stamp``; the first valid state starts the motion (t = 0 of the law).
``effort_controller/commands`` (std_msgs/Float64MultiArray, published)
    One command per answered state, ``data[i]`` for ``joints[i]`` [N m | N] (the ros2_control
    JointGroupEffortController convention). Never a non-finite value: if the law returns one, the
    last safe command (zeros before the first) is published instead, with a warning and a count.
``~/reference`` (sensor_msgs/JointState, published, same stamp as the state answered)
    ``name`` = joints, ``position`` = q_d [rad | m], ``velocity`` = dq_d [rad/s | m/s]: what is
    tracked.
``~/motion`` (sensor_msgs/JointState, published once per motion start, reliable)
    ``header.stamp`` = stamp of the state that is the motion's t = 0 (also a restarted plant's
    first answered state), ``name`` = joints, ``position`` = e(0) = q(0) - q_d(0) [rad | m],
    ``velocity`` = de(0) = dq(0) - dq_d(0) [rad/s | m/s]. Published with the first answer of the
    motion, before its ``~/reference``; ``itae_report`` takes each as a motion boundary.
``~/joint_trajectory`` (trajectory_msgs/JointTrajectory, subscribed, reliable, depth 10)
    joint_trajectory_controller's topic (docs/user-guide.md, "Trajectories"; core/control/trajectory.py,
    nodes/trajectory_input.py): checked on arrival (a refusal names its rule, is warned once per
    2 s per rule and counted, and changes nothing), taken in at the first state that reaches
    its ``header.stamp`` (zero: the next state) as a new motion: the spline for the DSMC laws,
    one set-point motion per point for the tvsl laws.
``~/sliding`` (sensor_msgs/JointState, published, same stamp)
    ``name`` = joints, ``position`` = sliding variable s [rad/s], ``velocity`` = slope c(t) of
    the switching line (TVSL; lambda for DSMC) [1/s], ``effort`` = switching gain (gamma_i of
    law 5 [N m], (D zeta)_i of law 6, eps_i(k) of the DSMC laws, 0 for the discrete TVSL).
``/diagnostics`` (diagnostic_msgs/DiagnosticArray, published every 1 s of steady time)
    One status named ``smc_controller: control loop`` (the node's name), ``hardware_id`` = the
    nominal model. ``level``: ERROR while joint_states are stale (state_timeout), WARN if since
    the previous message a state was dropped, a law output replaced, a stamp gap seen or a torque
    saturated at ``effort_limits``, else OK. ``values``: ``answered``, ``duplicate stamps``,
    ``dropped`` and ``dropped: <reason>`` per reason, ``non-finite law outputs replaced``,
    ``stamp gaps``, ``state timeouts``, ``motions started``, ``motions designed ahead``
    (nodes/motion_start.py), ``trajectories received``, ``trajectories refused`` (and
    ``trajectories refused: <rule>``), ``saturated steps:
    <joint>`` per joint (steps whose torque the controller's ``effort_limits`` clipped; a
    throttled warning too), ``law``, ``sample_time [s]``, ``last stamp gap [s]`` (once one
    was seen; a gap is a spacing >= 1.5 T or <= T / 2, warned once per spacing). The same
    counters are logged at exit. An answered state that comes 3 times (a lockstep plant
    re-sending it: it did not take the command, e.g. one for other joints) is an error
    naming the joints, every 2 s.

A state is answered only once somebody subscribes to the commands: an answer nobody can hear
would be lost, and in lockstep the re-sent state would then be dropped as already answered.
The commands are keep-last 1, reliable (nodes/qos_profiles.py); ``qos_overrides`` apply to them
and to ``joint_states``.

Lifecycle (rclpy.lifecycle; ``~/change_state``, ``~/get_state``; nodes/lifecycle.py):
configure loads the nominal model and checks the law (a failure is logged, the node stays
unconfigured), activate answers from the next state (a new motion, t = 0 there), deactivate and
shutdown publish the stop command and stop answering (after shutdown, finalized, the process
ends: exit 0), cleanup drops the model. A transition the current state does not have is
answered ``success: false`` with a warning and changes nothing. ``autostart``
(default true) configures and activates at start-up; a failure there is a start-up error (exit
2). The stop command (``stop_action``, core/control/hold.py: ``zero`` or ``hold`` = G^(q) at the last
measured q within effort_limits) is also published on a state timeout and on every way out of
the process that can be caught (SIGINT, SIGTERM, an exception: ``destroy_node``), and waited
for (acknowledged, at most 0.5 s) before the node goes away; it is sent only if the last
command was not already one. ``applied_effort``: ``state`` hands joint_states.effort to the law
as the torque held over the step, ``commands`` hands it None (the law's own record).

At a motion start the TVSL design of section 3 of paper 000 is logged per joint (e(0), A, t_f,
J of eq. 12 and the branch), matching ``tvsl_design`` (the motion start: nodes/motion_start.py).

Parameters: ``CONTROLLER_PARAMS`` of tvsl_control.core.params.tables. A valid live change takes effect
at the next state: the law is rebuilt from the merged parameters and resumes the running motion
(``new.resume(old)``); a new ``target_positions`` instead starts a new motion at the next state.
An invalid value is refused with the rule it breaks and the running law goes on.

``state_timeout``: no joint_states for that many periods of the node's clock (ROS time: with
``use_sim_time`` it follows ``clock``; checked every quarter of it, and found at two checks in
a row, so that one jump of the clock is not taken for a silence) after a motion started ->
one stop command (``stop_action``) is
published and a warning logged (the controller stops commanding: a ros2_control forward
controller would otherwise hold the last torque for ever; what the arm then does is the
driver's -- arm_sim's ``timeout_action``). With ``use_sim_time`` a ``/clock`` that jumps back
(``_on_clock_jump``) lets the next older state start a new motion as a timeout would. When states return the running motion resumes (its time is the stamps);
if they return with a stamp older than the last answered one (a restarted simulator), that
state starts a new motion (t = 0), as a restarted controller would. Either way the discrete
TVSL's observer starts again at the first state after the timeout (``reset_observer``): what the
plant held over the gap is unknown, so nothing from before it is used. If no new motion can
start from that state, it is dropped (not answered by the old motion's law) and the next
state tries again. With ``use_sim_time`` the
timeout counts simulated time, which stops with the simulator: nothing is then commanded in
lockstep anyway (arm_sim waits for an answer). In a lockstep run on wall time a stall of the
simulator longer than that would insert a command the simulator takes as an answer; lockstep
runs should use ``use_sim_time: true`` or a large ``state_timeout``.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.params.tables import CONTROLLER_PARAMS, ParameterError, build_law, check_used_by_law
from ..core.dynamics.joint_view import JointView, continuous_mask
from ..core.dynamics.urdf_arm import wrap_near
from . import codecs, executor, lifecycle
from .controller_status import WARN_EVERY, ControllerStatus
from .motion_start import Designer, MotionStart, fast_log, model_key, needs_torque_solver
from .qos_profiles import command_qos
from .parameters import NodeParameters, run_node
from .trajectory_input import TrajectoryNode

# History of the reliable publishers: the repair window of a subscriber that stalls (a recorder
# on a busy machine). 100 lost ~2 % of the messages to a recorder under CPU contention in
# lockstep (README, RELIABILITY); 1000 (2 s at 500 Hz) lost none, for ~3 MB.
PUBLISH_DEPTH = 1000
# copies of an answered state (a lockstep plant re-sends it every 0.2 s while no command it
# accepts came) before the controller says its answers are not taken
RESENT_ERROR = 3
DIAGNOSTICS_PERIOD = 1.0  # s (steady clock) between DiagnosticArray messages on /diagnostics

class SmcController(lifecycle.Managed, ControllerStatus, MotionStart, TrajectoryNode,
                    LifecycleNode):
    """The sliding-mode controller node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('smc_controller', **kwargs)
        self.transition_error = None
        self.params = NodeParameters(self, CONTROLLER_PARAMS, validate=self._validate,
                                     apply=self._apply)
        values = self.params.declare()
        self._values = values
        self._model_cache = (None, None)
        self._configured = False
        self._active = False
        self._commanding = False  # a command other than the stop command was the last one sent
        self._law = None
        self._law_name = values['law']
        self._joints = tuple(values['joints'])
        self._n = len(self._joints)
        self._view = self._lidx = self._wrap = None  # set by configure (URDF arms)
        self._T = float(values['sample_time'])
        self._T_ns = int(round(self._T * 1e9))

        # motion state
        self._t0_ns = None
        self._last_ns = -1
        self._q_start = None
        self._last_q = None
        self._last_dq = None
        self._pending = None  # (values, model, restart) of an accepted parameter change
        self._design = None   # a new motion designed in a thread (nodes/motion_start.py)
        self._designer = None  # that thread, started at configure in real time
        self._real_time = False  # use_sim_time false (at configure): design new motions ahead
        self._motion_log = []  # a motion start's lines, logged after its first answer
        self._safe = []
        self._names_seen = None
        self._idx = None
        self._cmd_matched = False
        # counters
        self.answered = 0
        self.duplicates = 0
        self._resent = 0  # copies of the last answered state since it was answered
        self.dropped = {}
        self.unsafe = 0
        self.gaps = 0
        self._gap_ns = None  # spacing of the last stamp gap [ns]
        self._gap_said = None  # (monotonic time [s], spacing [ns]) of the last gap logged
        self._unanswered = 0
        self.timeouts = 0
        self.motions = 0
        self.designed_ahead = 0
        self.stops = 0
        self.saturated = np.zeros(0, dtype=np.int64)  # steps with the joint's torque clipped
        self._diag_last = None  # counters at the previous diagnostics message

        self._cmd_msg = Float64MultiArray()
        self._ref_msg = JointState()
        self._sl_msg = JointState()
        qos = QoSProfile(depth=PUBLISH_DEPTH)  # reliable; room for a starved recorder
        # commands: keep-last 1 (command_qos), overridable through qos_overrides.*
        self._cmd_pub = codecs.publisher(self.create_publisher(
            Float64MultiArray, 'effort_controller/commands', command_qos(),
            qos_overriding_options=QoSOverridingOptions.with_default_policies()))
        self._ref_pub = codecs.publisher(self.create_publisher(JointState, '~/reference', qos))
        self._sl_pub = codecs.publisher(self.create_publisher(JointState, '~/sliding', qos))
        # a few messages per run: the plain rclpy publisher (no hot-path codec needed)
        self._motion_pub = self.create_publisher(JointState, '~/motion', QoSProfile(depth=100))
        self._announce = False  # the motion start is still to be published
        # depth 1: after a stall the newest state is answered, not a backlog whose commands would
        # arrive too late to be applied to the states they were computed for (which the discrete
        # TVSL's observer would misread as a disturbance); the skip is handled in _gap.
        # Best effort unless TVSL_EXECUTOR=default (executor.state_qos): no per-sample
        # acknowledgement traffic on the hot path; a lost state is re-sent by arm_sim (lockstep)
        # or superseded by the next one (real time)
        self._sub = self.create_subscription(
            JointState, 'joint_states', self._on_state, executor.state_qos(),
            qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self._init_trajectory_input()  # ~/joint_trajectory (nodes/trajectory_input.py)
        self._timeout_timer = None
        self._idle = False
        self._after_timeout = False  # the next answered state is the first after a state timeout
        self._progress = (0, 0)
        self._stale_once = False  # the last check already found no progress past the timeout
        self._make_timeout_timer(int(values['state_timeout']))
        # with use_sim_time a clock that jumps back is a restarted plant (see _on_clock_jump)
        self._clock_went_back = False
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False),
            post_callback=self._on_clock_jump)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        if values['autostart']:
            lifecycle.autostart(self)
        else:
            self.get_logger().info('autostart is false: unconfigured; waiting for '
                                   '~/change_state (configure, then activate)')

    # ------------------------------------------------------------------ lifecycle
    def _configure(self) -> None:
        """Load the nominal model and check that the law builds (a bad one fails configure)."""
        values = self.params.values
        model = self._nominal(values)
        joints = tuple(values['joints']) or tuple(model.joint_names)
        if len(joints) != model.n:
            raise ParameterError(f'joints has {len(joints)} names, the model {model.name} has '
                                 f'{model.n} joints')
        if len(set(joints)) != len(joints):
            raise ParameterError(f'joints = {list(joints)} has duplicate names')
        law = build_law(values, model=model)  # start-up check; rebuilt at motion start
        if needs_torque_solver(law):
            import scipy.optimize  # noqa: F401 -- now, not in the first motion's first answer
        self._model_cache = (model_key(values), model)
        self._values = values
        self._real_time = not self.get_parameter('use_sim_time').value
        if self._real_time and self._designer is None:
            self._designer = Designer()  # now: starting a thread costs the loop ~0.4 ms
        self._joints = joints
        self._n = model.n
        # URDF arms (core/dynamics/joint_view.py): the joints not in `joints` are locked where measured;
        # continuous joints' errors are taken the short way round
        self._view = model if isinstance(model, JointView) else None
        self._lidx = None
        mask = continuous_mask(model)
        self._wrap = mask if mask.any() else None
        self._law = law
        self._safe = [0.0] * self._n
        if len(self.saturated) != self._n:
            self.saturated = np.zeros(self._n, dtype=np.int64)
        self._ref_msg.name = list(joints)
        self._sl_msg.name = list(joints)
        self._names_seen = None
        self._configured = True
        self.get_logger().info(
            f'configured: law {self._law_name} on {model.name}, joints {list(joints)}, '
            f'T = {self._T:g} s, stop_action {values["stop_action"]}')

    def _activate(self) -> None:
        """Start answering: the next state starts a new motion (t = 0)."""
        if self._pending is not None:  # parameters changed while inactive
            self._values, model = self._pending[:2]
            self._model_cache = (model_key(self._values), model)
            self._pending = None
        self._drop_design()
        self._t0_ns = None
        self._last_ns = -1
        self._idle = False
        self._after_timeout = False
        self._progress = (self.answered, self.get_clock().now().nanoseconds)
        self._active = True
        self.get_logger().info('active: the motion starts at the next joint_states')

    def _deactivate(self, why: str) -> None:
        """Stop answering; the stop command is the last one sent."""
        was = self._active
        self._active = False
        self._drop_design()
        self._log_motion()
        if self._configured:
            self._publish_stop(why, wait=True)
        if was:
            self.get_logger().info(f'{why}: inactive, not answering joint_states')

    def _cleanup(self) -> None:
        self._configured = False
        self._law = None
        self._model_cache = (None, None)

    # ------------------------------------------------------------------ parameters
    def _validate(self, values: dict, changed: tuple) -> None:
        """Build (and trial-start) a candidate law; raises ValueError. No side effects."""
        check_used_by_law(self._law_name, changed)
        model = self._nominal(values)
        restart = 'target_positions' in changed
        started = self._t0_ns is not None
        q_start = (self._last_q if restart else self._q_start) if started else None
        law = build_law(values, model=model, q_start=q_start)
        if started:
            if restart:
                if needs_torque_solver(law):
                    # the torque-feasible search cannot refuse a motion (no feasible rate: the
                    # paper's lines, saturating) and took 4-13 ms of this callback, i.e. of the
                    # control path, on a 7-joint arm: the trial designs without it; scipy is
                    # imported now, not in the motion's first answer
                    import scipy.optimize  # noqa: F401
                    law.torque_feasible = False
                law.start(0.0, self._last_q, self._last_dq)
            else:
                law.resume(self._law)

    def _apply(self, values: dict, changed: tuple) -> None:
        model = self._nominal(values)
        if self._view is not None and model is not self._view:  # a new model: keep the locks
            model.lock(self._view.locked_positions)
            self._view = model
        self._model_cache = (model_key(values), model)
        restart = 'target_positions' in changed or (
            self._pending is not None and self._pending[2])
        self._pending = (values, model, restart)
        if 'state_timeout' in changed:
            self._make_timeout_timer(int(values['state_timeout']))
        fast_log(self.get_logger(), 'info',  # (on the executor: a stall of the loop)
            f'parameters changed: {", ".join(changed)}; '
            f'{"a new motion starts" if restart else "the law is retuned"} at the next state')

    def _make_timeout_timer(self, periods: int) -> None:
        if self._timeout_timer is not None:
            self.destroy_timer(self._timeout_timer)
        self._timeout = periods * self._T
        self._timeout_timer = self.create_timer(max(self._timeout / 4.0, 1e-3),
                                                self._check_timeout)

    # ------------------------------------------------------------------ helpers
    def _drop(self, why: str, detail: str = '') -> None:
        self.dropped[why] = self.dropped.get(why, 0) + 1
        self.get_logger().warn(
            f'dropped joint_states: {why}{detail} ({sum(self.dropped.values())} dropped so far)',
            throttle_duration_sec=WARN_EVERY)

    def _index(self, names) -> bool:
        """Map msg.name into the joints order; False (and a drop) if it cannot be done."""
        if len(set(names)) != len(names):
            self._drop('duplicate joint names', f' {list(names)}')
            return False
        pos = {nm: i for i, nm in enumerate(names)}
        missing = [j for j in self._joints if j not in pos]
        if missing:
            self._drop('missing joints', f' {missing} (got {list(names)})')
            return False
        self._idx = [pos[j] for j in self._joints]
        if self._view is not None:  # a locked joint missing from the state stays where it was
            self._lidx = [(k, pos[j]) for k, j in enumerate(self._view.locked_names) if j in pos]
        self._names_seen = list(names)
        return True

    def _lock(self, pos) -> None:
        """Lock the joints outside `joints` at their measured positions (a subset of the model)."""
        if self._lidx:
            # on Python floats: per-element writes into an array cost ~0.1 us each, and a
            # mobile manipulator locks tens of joints (TIAGo: 41) on every state
            q_locked = self._view.locked_positions.tolist()
            for k, i in self._lidx:
                q_locked[k] = pos[i]
            if all(map(math.isfinite, q_locked)) and self._view.lock(q_locked):
                self.get_logger().debug(f'locked joints rebuilt at {q_locked}')

    def _near_target(self, law, tau: float, q):
        """q with each continuous joint moved by whole turns to within pi of q_d(tau)."""
        if self._wrap is None:
            return q
        return wrap_near(q, law.reference(tau)[0], self._wrap)

    # ------------------------------------------------------------------ hot path
    def _on_state(self, msg: JointState) -> None:
        if not self._active:
            return  # unconfigured or inactive: not answering (lifecycle)
        st = msg.header.stamp
        ns = st.sec * 1_000_000_000 + st.nanosec
        if ns <= self._last_ns:
            if ns == self._last_ns:
                self.duplicates += 1
                self._resent += 1
                if self._resent >= RESENT_ERROR:
                    self._not_taken(ns)
                return
            if not (self._idle or self._clock_went_back):
                self._drop('stamp older than the last answered one',
                           f' ({ns * 1e-9:.6f} s < {self._last_ns * 1e-9:.6f} s)')
                return
            self._plant_restarted(ns)  # stale, and now states from an earlier time: answer them
        names = msg.name
        if names != self._names_seen and not self._index(names):
            return
        pos, vel = msg.position, msg.velocity
        m = len(names)
        if len(pos) != m or len(vel) != m:
            self._drop('array lengths differ from name',
                       f' ({m} names, {len(pos)} positions, {len(vel)} velocities)')
            return
        idx = self._idx
        q = np.array([pos[i] for i in idx])
        dq = np.array([vel[i] for i in idx])
        if not (np.isfinite(q).all() and np.isfinite(dq).all()):
            self._drop('non-finite position or velocity')
            return
        if self._view is not None:
            self._lock(pos)
        if not self._cmd_matched:
            if self._cmd_pub.get_subscription_count() == 0:
                self._unanswered += 1
                if self._unanswered == 1:
                    self.get_logger().info('joint_states arrive but nobody subscribes to '
                                           'effort_controller/commands yet; not answering')
                return
            self._cmd_matched = True
        if self._pending is not None and not self._swap(ns, q, dq):
            return
        if self._t0_ns is not None and ns != self._t0_ns \
                and abs(ns - self._last_ns - self._T_ns) * 2 >= self._T_ns:
            self._gap(ns)  # a state skipped (>= 1.5 T), or one too soon (<= T / 2)
        if (self._traj.due(ns) or self._set_point_ahead is not None) \
                and not self._take_trajectory(ns, q, dq) and not self._running(ns):
            return  # a trajectory's motion designed ahead, and none running to answer
        if self._t0_ns is None:
            try:
                if not self._start(self._values, ns, q, dq, self._values,
                                   self._model_cache[1], self._reference):
                    return  # designed ahead: not answered meanwhile, the plant holds its own
            except ValueError as exc:
                self._drop('cannot start a motion here', f': {exc}')
                return
        if self._after_timeout:
            # the first state after a state timeout (the running motion resumes, or a new one
            # started just now): what the plant held over the gap is unknown -- the last
            # command, then the zero one, or a driver's own fallback -- so the discrete TVSL's
            # observer starts again here instead of estimating across the gap
            self._after_timeout = False
            reset = getattr(self._law, 'reset_observer', None)
            if reset is not None:
                reset()
        eff = msg.effort  # the torque arm_sim held over the step that ended here
        applied = np.array([eff[i] for i in idx]) \
            if len(eff) == m and self._values['applied_effort'] == 'state' else None
        if applied is not None and not np.isfinite(applied).all():
            applied = None
        try:
            tau = (ns - self._t0_ns) * 1e-9
            out = self._law.step(tau, self._near_target(self._law, tau, q), dq, applied)
            u = out.u.tolist()
            ok = all(map(math.isfinite, u))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            out, ok = None, False
            self.get_logger().error(f'law step failed: {exc}', throttle_duration_sec=WARN_EVERY)
        if ok:
            self._safe = u
            if out.saturated.any():
                self._on_saturated(out.saturated)
        else:
            self.unsafe += 1
            u = self._safe
            self.get_logger().warn(
                f'the law returned a non-finite torque at t = {(ns - self._t0_ns) * 1e-9:.6f} s;'
                f' publishing the last safe command ({self.unsafe} so far)',
                throttle_duration_sec=WARN_EVERY)
        self._cmd_msg.data = u
        self._cmd_pub.publish(self._cmd_msg)
        self._commanding = True
        self._last_ns = ns
        self._resent = 0
        self._last_q, self._last_dq = q, dq
        self.answered += 1
        if ok:
            if self._announce:
                self._publish_motion(q, dq, out)
            self._publish_outputs(st, out)
        if self._motion_log:
            self._log_motion()

    def _publish_outputs(self, stamp, out) -> None:
        """The law's reference on ``~/reference`` and its lines on ``~/sliding`` (state's stamp)."""
        ref, sl = self._ref_msg, self._sl_msg
        ref.header.stamp = stamp
        ref.position = out.q_d.tolist()
        ref.velocity = out.dq_d.tolist()
        self._ref_pub.publish(ref)
        sl.header.stamp = stamp
        sl.position = out.s.tolist()
        sl.velocity = out.c.tolist()
        sl.effort = out.gain.tolist()
        self._sl_pub.publish(sl)

    def _publish_motion(self, q, dq, out) -> None:
        """The motion start on ``~/motion`` (see the module docstring), at its t = 0 stamp."""
        self._announce = False
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self._t0_ns, 1_000_000_000)
        msg.name = list(self._joints)
        msg.position = (q - out.q_d).tolist()
        msg.velocity = (dq - out.dq_d).tolist()
        self._motion_pub.publish(msg)

    # ------------------------------------------------------------------ state timeout
    def _check_timeout(self) -> None:
        if self._t0_ns is None or not self._active:
            return
        now = self.get_clock().now().nanoseconds
        count, since = self._progress
        if self.answered != count:
            self._progress = (self.answered, now)
            self._stale_once = False
            if self._idle:
                self._idle = False
                self.get_logger().info('joint_states are back: commanding again')
        elif not self._idle and now - since > self._timeout * 1e9:
            # two checks in a row (a quarter timeout apart): one jump of the node's clock (a
            # /clock that starts or leaps) is not a silence -- in lockstep the stop command
            # would be taken for an answer
            if not self._stale_once:
                self._stale_once = True
                return
            self._stale_once = False
            self._idle = True
            self._after_timeout = True
            self.timeouts += 1
            # no waiting for acknowledgement here: the executor keeps serving
            self._publish_stop(f'no joint_states for {self._timeout:g} s', wait=False)
            self.get_logger().warn('waiting for joint_states')

    def _on_clock_jump(self, jump) -> None:
        """ROS time went back (use_sim_time and a restarted simulator or bag replay): the next
        state older than the last answered one starts a new motion instead of being dropped --
        the state timeout, counted in this clock, would never fire to allow it."""
        if jump.delta.nanoseconds < 0 and self._t0_ns is not None:
            self._clock_went_back = True

    def _plant_restarted(self, ns: int) -> None:
        """After a state timeout, a stamp older than the last answered one: the plant (or its
        clock) restarted. Its state starts a new motion, as a restarted controller would."""
        self.get_logger().warn(
            f'joint_states restarted at stamp {ns * 1e-9:.6f} s (the last answered one was '
            f'{self._last_ns * 1e-9:.6f} s): a new motion starts from this state')
        self._last_ns = -1
        self._clock_went_back = False
        self._after_timeout = True  # what was held across the restart is unknown
        if self._pending is None:
            self._pending = (self._values, self._model_cache[1], True)
        else:
            self._pending = (*self._pending[:2], True)

    def begin(self) -> None:
        pass

    def finish(self) -> int:
        self._log_motion()
        self.log_summary()
        return 0


def main(args=None) -> int:
    return run_node('smc_controller', SmcController, args)


if __name__ == '__main__':
    sys.exit(main())
