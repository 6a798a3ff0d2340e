"""arm_sim: a simulated arm that integrates its own dynamics and publishes ``joint_states`` every T.

Topics (relative names, so ``__ns`` moves them):

``joint_states`` (sensor_msgs/JointState, published)
    ``header.stamp`` = simulation time of the state (t = 0 at start, k T after k steps);
    ``name`` = the model's joint names; ``position`` [rad | m]; ``velocity`` [rad/s | m/s];
    ``effort`` = torque [N m | N] applied over the step that ended at this state (after
    ``effort_limits``; its time-weighted mean when a command took effect within the step;
    0 while braked), zeros for the first state.
``effort_controller/commands`` (std_msgs/Float64MultiArray, subscribed)
    ``data[i]`` for the joint ``joints[i]`` (the ros2_control JointGroupEffortController
    convention; empty ``joints``: the model's joints in its order). The joints of the URDF that
    are not in ``joints`` (a gripper) are held where they start by a critically damped hold
    from the arm's own model, w = 50 rad/s (``core.dynamics.position_hold.hold_torque``), as a gripper's own
    controller would. The last good command is held (zero-order hold, from the instant it takes
    effect: Command timing below) and saturated at ``effort_limits`` (empty: the URDF's
    ``<limit effort>``). A continuous joint's position is its angle, unwrapped (it accumulates
    over turns, as the integral of its velocity). A
    command of the wrong length or with NaN/inf is dropped, counted and warned about (at most
    once per 2 s); the last good command stays.
``/clock`` (rosgraph_msgs/Clock, published when ``publish_clock``)
    the simulation time of each published state. Absolute: ROS nodes with ``use_sim_time``
    subscribe ``/clock`` whatever their namespace, so a namespaced arm_sim still drives them.
``/diagnostics`` (diagnostic_msgs/DiagnosticArray, published every 1 s of steady time)
    One status ``arm_sim: command timing`` (the node's name), ``hardware_id`` = the model.
    ``level`` WARN if since the previous message a step missed its period, else OK. ``values``:
    ``command_timing``, ``command_delay``, the measured delay ``delay median [ms]``, ``delay p99
    [ms]``, ``commands applied``, ``steps``, ``missed steps`` since the previous message, the
    same over the run (``run: ...``), ``commands in flight``.

Modes
-----
Lockstep (``lockstep: true``): publish state k, wait for a command, integrate to k+1 inside the
command callback and publish k+1 -- deterministic, and as fast as the round trip allows. State 0
goes out once ``joint_states`` has ``wait_for_subscribers`` matched subscribers (e.g. 2: the
controller and a recorder) and, with ``publish_clock``, ``clock`` as many (or after 1 s more:
not every subscriber of joint_states takes clock), so that nobody misses the start; commands
before it are ignored. If no
command arrives within 0.2 s the pending state is published again (same stamp), so a controller
that connects late loses nothing; a controller answers each stamp once, so re-sends are harmless.

Real time (``lockstep: false``): a thread keeps a wall-clock schedule with absolute deadlines
t_start + k T (no drifting sleeps). At each deadline it takes the commands that arrived,
integrates one step and publishes. Until the first command takes effect the arm is held at its
initial state (brakes on; states are still published on schedule). After that, no command for
``command_timeout`` periods (states published without an answer; a stall of arm_sim itself
does not count) applies the ``timeout_action`` torque (logged once, and again when commands return):
``zero`` (default; torque off -- under gravity the arm falls, the planar arm swings as a
frictionless double pendulum) or ``hold`` (C(q, dq) dq + G(q) - D(q) (2 w dq + w^2 (q - q_hold))
with w = 20 rad/s, from the arm's own model: gravity compensated, the arm brought back to
q_hold, where it was when the timeout began, critically damped -- the simulated equivalent of a
drive holding position on loss of commands; still saturated at ``effort_limits``). In lockstep
nothing is integrated without a command: the arm waits, and the pending state is re-sent, so a
restarted controller picks up there. Achieved rate, worst
lateness (wake-up time after the deadline), schedule resets (a stall of more than 10 periods
restarts the schedule instead of running a burst of catch-up steps) and steps that had no fresh
command are logged at exit.

Command timing
--------------
``command_delay`` = d [periods] and ``command_timing`` say when a command takes effect (the
rules: :mod:`tvsl_control.core.sim.command_timing`; this node's side: :mod:`.command_timing`).
Lockstep: the answer to state k is held over [t_k+d, t_k+d+1]; arm_sim still waits for it
before integrating [t_k, t_k+1] (deterministic), then applies the answer to state k-d; steps
k < d are braked (the state does not move, effort 0). Real time, physics on the wall clock:
t_k is the instant (steady clock) state k was published, and a command that arrives after
it takes effect at

* ``arrival`` (default): t_k + (its arrival - that instant): the step is integrated in pieces,
  the old torque until then, the new one after; a command that arrives once the period is
  over (arm_sim late to publish the next state) from the start of the next one;
* ``next_period``: t_{k+1}, the next period boundary (ros2_control's read-update-write: the
  answer to state k is held over [t_k+1, t_k+2] at best);
* ``sample``: t_k, the whole period (the ideal loop: as if the simulation waited for it);

and ``command_delay`` adds d whole periods to that instant (t_m + tau -> t_{m+d} + tau). Of
commands taking effect at the same instant the newest wins. The measured delay of a command
is the instant it took effect minus t_j, j the newest state published before it arrived (a
command carries no stamp; smc_controller answers the newest state it has); a step missed its
period when no command arrived within T of its state's publication and before the next one.
Exit summary and ``/diagnostics``: median, p99 (resolution T / 1000) and missed steps.
``TVSL_TIMING_FILE`` also gets, per command, its arrival and where it took effect.

``duration`` > 0 stops the run after that much simulated time (lockstep: once the last state has
been answered) and exits 0 with a one-line summary (steps, sim time, wall time, real-time factor).
Position limits
---------------
The URDF's position limits are end stops (:mod:`tvsl_control.core.sim.end_stop`): a joint that
ends a step past its limit is put back on it and its velocity into the limit set to 0 (an
inelastic stop; the held torque is still applied, so a joint pushed into its stop stays there).
The first time a joint reaches a stop it is logged by name (``l_gripper_l_finger_joint reached
its lower limit 0 m ...``), and the exit summary counts the steps each joint ended on one. A
gripper finger that starts at its limit and sags under gravity just rests there.

A non-finite state, or one beyond 1e6 rad (m) or rad/s (m/s), stops the run with an error
naming the joints and exit code 1 -- the bad state is not published. A parameter problem at
start-up exits with code 2 (an ``initial_positions`` outside a joint's limits names the joint).
"""
from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.sim.end_stop import unit
from ..core.params.tables import PLANT_PARAMS, ParameterError, build_plant
from ..core.sim.plant import GRIPPER_HOLD_OMEGA, Plant, PlantDiverged
from . import codecs
from .command_timing import PlantTiming
from .parameters import NodeParameters, run_node
from .timing import Timing

RESEND_AFTER = 0.2  # s without a command before a lockstep state is published again
CLOCK_GRACE = 1.0  # s the first lockstep state waits for clock to have wait_for_subscribers
RESYNC_AFTER = 10  # periods of lateness after which the real-time schedule restarts
WARN_EVERY = 2.0  # s between repeated warnings about bad commands
# History of the reliable publishers: the repair window of a subscriber that stalls (a recorder
# on a busy machine). 100 lost ~2 % of the messages to a recorder under CPU contention in
# lockstep (README, RELIABILITY); 1000 (2 s at 500 Hz) lost none, for ~3 MB.
PUBLISH_DEPTH = 1000
DIAGNOSTICS_PERIOD = 1.0  # s (steady clock) between DiagnosticArray messages on /diagnostics


class ArmSim(Node):
    """The simulated arm (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('arm_sim', **kwargs)
        self.params = NodeParameters(self, PLANT_PARAMS, validate=self._validate,
                                     apply=self._apply)
        values = self.params.declare()
        setup = self._validate(values, ())
        self._T = setup.sample_time
        self._T_ns = int(round(self._T * 1e9))
        self._lockstep = bool(values['lockstep'])
        dur = float(values['duration'])
        self._N = int(round(dur / self._T)) if dur > 0 else None
        self._wait_for = int(values['wait_for_subscribers']) if self._lockstep else 0
        self._published = False  # lockstep: state 0 is out (after the subscriber handshake)
        self._clock_wait = None  # when joint_states had its subscribers, clock not yet
        model = setup.model
        self._n = model.n
        self._names = model.joint_names
        self._types = model.joint_types
        # THE plant (core/sim/plant.py): integration, brakes, held joints (`joints`: command
        # data[i] drives model joint commanded[i]), end stops, divergence, timeout action
        self.plant = Plant(model, self._T, setup.q0, setup.dq0, commanded=setup.commanded,
                           disturbance=setup.disturbance, effort_limits=setup.effort_limits,
                           substeps=int(values['substeps']),
                           command_delay=int(values['command_delay']),
                           command_timeout=int(values['command_timeout']),
                           timeout_action=str(values['timeout_action']))
        self._n_cmd = self.plant.n_cmd
        self._cmd_names = [model.joint_names[i] for i in self.plant.commanded]
        self._effort = [0.0] * self._n
        self._cmd = None  # (seq, u, states published when it came) of the last good command
        self._cmd_seq = 0
        self._bad_commands = 0
        self._bad_length = None  # values in the last command, if dropped for its length
        self._resends = 0
        self.done = False
        self.exit_code = 0
        self._summary_logged = False
        self._t_first_step = None
        self._t_end = None
        self._sent_wall = 0.0
        # real-time statistics
        self._rt_steps = 0
        self._rt_start = None
        self._worst_late = 0.0
        self._late_sum = 0.0
        self._resyncs = 0
        self._stale = 0

        # reliable; a deep history lets a briefly starved subscriber (a recorder) catch up
        qos = QoSProfile(depth=PUBLISH_DEPTH)
        self._js = JointState()
        self._js.name = list(model.joint_names)
        self._pub = codecs.publisher(self.create_publisher(JointState, 'joint_states', qos))
        self._clock_pub = None
        if values['publish_clock']:
            self._clock_msg = ClockMsg()
            self._clock_pub = codecs.publisher(self.create_publisher(ClockMsg, '/clock', qos))
        # depth 1: the newest command; the standard qos_overrides apply (e.g.
        # qos_overrides./effort_controller/commands.subscription.depth), as on the controller
        self._sub = self.create_subscription(
            Float64MultiArray, 'effort_controller/commands', self._on_command, QoSProfile(depth=1),
            qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timing = Timing()  # TVSL_TIMING_FILE: publish / command receipt times
        # command_delay, command_timing: when each command takes effect, the measured delay
        self._ct = PlantTiming(self._T, int(values['command_delay']),
                               str(values['command_timing']), self._lockstep,
                               record=self._timing.path is not None,
                               schedule=self.plant.schedule)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics,
                                             clock=self._steady)
        self._thread = None
        self._stop = threading.Event()
        self._resend_timer = None
        if self._lockstep:
            self._resend_timer = self.create_timer(0.05, self._check_resend, clock=self._steady)
        self.get_logger().info(
            f'{model.name}: {self._n} joints {list(model.joint_names)}, T = {self._T:g} s, '
            f'{"lockstep" if self._lockstep else "real time"}, '
            f'command_delay {self._ct.delay}, command_timing {self._ct.timing}, '
            f'duration {"unlimited" if self._N is None else f"{self._N * self._T:g} s"}, '
            f'q(0) = {self.plant.q.tolist()}')
        if self.plant.mapped:
            names = model.joint_names
            self.get_logger().info(
                f'commands for {[names[i] for i in self.plant.commanded]}; held where they '
                f'start (w = {GRIPPER_HOLD_OMEGA:g} rad/s): {[names[i] for i in self.plant.held]}')

    # ------------------------------------------------------------------ parameters
    def _validate(self, values: dict, changed: tuple):
        setup = build_plant(values)
        if not changed:  # start-up: the initial state must be inside the model's domain
            m = setup.model
            bad = np.flatnonzero((setup.q0 < m.position_lower) | (setup.q0 > m.position_upper))
            if bad.size:
                i = int(bad[0])
                side = 'lower' if setup.q0[i] < m.position_lower[i] else 'upper'
                raise ParameterError(
                    f'initial_positions[{i}] = {setup.q0[i]:g} for {m.joint_names[i]} is outside '
                    f'its URDF position limits [{m.position_lower[i]:g}, '
                    f'{m.position_upper[i]:g}]: it breaks the {side} limit'
                    + (f' ({bad.size - 1} more joints outside theirs)' if bad.size > 1 else ''))
            why = m.singular_at(setup.q0)
            if why is not None:
                raise ParameterError(f'initial_positions = {setup.q0.tolist()}: {why}')
        return setup

    def _apply(self, values: dict, changed: tuple):
        setup = build_plant(values)
        self.plant.retune(setup.model, setup.disturbance, setup.effort_limits,
                          command_timeout=int(values['command_timeout']),
                          timeout_action=str(values['timeout_action']))
        self.get_logger().info(f'parameters changed: {", ".join(changed)}')

    # ------------------------------------------------------------------ stepping
    def _publish(self):
        plant = self.plant
        ns = plant.k * self._T_ns
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        js = self._js
        js.header.stamp = stamp
        js.position = plant.q.tolist()
        js.velocity = plant.dq.tolist()
        js.effort = self._effort
        self._timing.published()
        self._ct.published(plant.k)
        self._pub.publish(js)
        if self._clock_pub is not None:
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)

    def _advance(self, last_command=None) -> None:
        """Step the plant k -> k+1 (core/sim/plant.py) and publish k+1; PlantDiverged on a bad
        state (not published)."""
        step = self.plant.advance(last_command)
        self._ct.took(step.delays)
        if step.timeout == 'began':
            self.get_logger().warn(
                f'no command for {self.plant.command_timeout} periods '
                f'({self.plant.command_timeout * self._T:g} s): applying '
                + ('zero torque' if self.plant.timeout_action == 'zero' else
                   'the hold torque (position held, gravity compensated)'))
        elif step.timeout == 'ended':
            self.get_logger().info('commands are back: applying them again')
        if step.stops is not None:
            self._at_stop(step.stops)
        self._effort = self.plant.effort.tolist()
        self._publish()

    def _at_stop(self, hit) -> None:
        """Say so at a joint's first step on an end stop (the plant counts them): one line per
        step, however many joints (TIAGo's hand puts 17 joints on their stops at its first
        step; a log line costs ~0.4 ms of the lockstep loop)."""
        plant = self.plant
        first = [i for i in hit.tolist() if plant.stop_steps[i] == 1]
        if not first:
            return
        q, stops = plant.q, plant.stops
        said = []
        for i in first:
            side = stops.side(i, q[i])
            limit = stops.lower[i] if side == 'lower' else stops.upper[i]
            said.append((self._names[i], side, f'{limit:g} {unit(self._types[i])}'))
        when = f'at t = {plant.k * self._T:.6f} s'
        held = 'position clamped, velocity into the limit zeroed'
        if len(said) == 1:
            name, side, limit = said[0]
            self.get_logger().info(f'{name} reached its {side} limit {limit} {when}: an end '
                                   f'stop holds it there ({held})')
        else:
            self.get_logger().info(
                f'{len(said)} joints reached an end stop {when} (each held there: {held}): '
                + ', '.join(f'{name} its {side} limit {limit}' for name, side, limit in said))

    def _diverged(self, exc: PlantDiverged) -> None:
        self.get_logger().error(f'simulation diverged, stopping: {exc}')
        self.exit_code = 1
        self._end()

    def _end(self) -> None:
        if not self.done:
            self._t_end = time.monotonic()
            self.done = True
            self._stop.set()

    def _finish(self) -> None:
        self._end()
        self.log_summary()

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg: Float64MultiArray) -> None:
        self._timing.received()
        data = msg.data
        if len(data) != self._n_cmd:
            # a controller for other joints: every command of it is dropped (an error, repeated)
            self._bad_commands += 1
            self._bad_length = len(data)
            self.get_logger().error(
                f'dropped a command with {len(data)} values, expected {self._n_cmd}: one per '
                f'commanded joint {self._cmd_names} ({self._bad_commands} so far); the '
                "controller's joints must be these, in this order; holding the last good "
                'command', throttle_duration_sec=WARN_EVERY)
            return
        if not all(map(math.isfinite, data)):
            self._bad_commands += 1
            self.get_logger().warn(
                f'dropped a command with non-finite values ({self._bad_commands} so far); '
                'holding the last good command', throttle_duration_sec=WARN_EVERY)
            return
        self._bad_length = None
        u = np.array(data, dtype=float)
        self._cmd_seq += 1
        self._cmd = (self._cmd_seq, u, self.plant.k)   # k: the states published until it came
        if not self._lockstep:
            self._ct.received(u)
            return
        if self.done or not self._published:
            return
        if self._t_first_step is None:
            self._t_first_step = time.monotonic()
        k = self.plant.k
        if self._N is not None and k >= self._N:
            self._finish()  # the last state has been answered
            return
        self._ct.answer(k, u)  # held over [t_k+d, t_k+d+1]
        try:
            self._advance()
        except PlantDiverged as exc:
            self._diverged(exc)
            return
        self._sent_wall = time.monotonic()

    def _check_resend(self) -> None:
        if not self._published:
            self._publish_first()
            return
        if self.done or time.monotonic() - self._sent_wall < RESEND_AFTER:
            return
        self._resends += 1
        if self._bad_length is not None:  # answered, but not with a command it can apply
            self.get_logger().error(
                f'lockstep: waiting for a command of {self._n_cmd} values for state {self.plant.k} '
                f'(t = {self.plant.k * self._T:g} s), one per joint {self._cmd_names}; the '
                f'controller answered with {self._bad_length} values ({self._bad_commands} '
                'dropped so far): re-sending the state', throttle_duration_sec=WARN_EVERY)
        elif self._resends == 1 or self._resends % 25 == 0:
            self.get_logger().info(
                f'no command for state {self.plant.k} (t = {self.plant.t:g} s) within '
                f'{RESEND_AFTER:g} s; re-sending it (waiting for the controller)')
        self._pub.publish(self._js)
        if self._clock_pub is not None:
            self._clock_pub.publish(self._clock_msg)
        self._sent_wall = time.monotonic()

    # ------------------------------------------------------------------ real time
    def _run_realtime(self) -> None:
        T = self._T
        start = time.monotonic()
        self._rt_start = start
        self._publish()
        j = 0  # deadline index since `start`
        try:
            while not self._stop.is_set():
                j += 1
                deadline = start + j * T
                delay = deadline - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                now = time.monotonic()
                late = now - deadline
                self._late_sum += late
                if late > self._worst_late:
                    self._worst_late = late
                if late > RESYNC_AFTER * T:
                    self._resyncs += 1
                    start, j = now, 0
                if self._stop.is_set():
                    break
                cmd = self._cmd
                fresh = self._ct.collect(self.plant.k)
                # brakes until the first command takes effect (command_timing, _delay); the
                # plant applies timeout_action past command_timeout periods of silence
                self._advance(None if cmd is None else cmd[2])
                if cmd is not None and not fresh:
                    self._stale += 1
                self._rt_steps += 1
                if self._N is not None and self.plant.k >= self._N:
                    self._finish()
                    break
        except PlantDiverged as exc:
            self._diverged(exc)
        except Exception as exc:  # noqa: BLE001 -- never a silently dead stepping thread
            self.get_logger().error(f'real-time loop failed: {type(exc).__name__}: {exc}')
            self.exit_code = 1
            self._end()

    # ------------------------------------------------------------------ lifecycle
    def _publish_first(self) -> None:
        """Lockstep: state 0 goes out once joint_states has `wait_for_subscribers` readers."""
        have = self._pub.get_subscription_count()
        if have < self._wait_for:
            if not self._waiting_logged:
                self._waiting_logged = True
                self.get_logger().info(
                    f'waiting for {self._wait_for} subscribers of joint_states (have {have}) '
                    'before publishing the first state')
            return
        # clock's subscriptions (a recorder's, a use_sim_time controller's) are matched
        # separately, a moment later: wait for as many, or CLOCK_GRACE at most
        if self._clock_pub is not None and \
                self._clock_pub.get_subscription_count() < self._wait_for:
            if self._clock_wait is None:
                self._clock_wait = time.monotonic()
            if time.monotonic() - self._clock_wait < CLOCK_GRACE:
                return
        self._published = True
        self._publish()
        self._sent_wall = time.monotonic()

    def start(self) -> None:
        """Publish state 0 (lockstep, after the subscriber handshake) or start the real-time
        thread."""
        if self._lockstep:
            self._waiting_logged = False
            self._publish_first()
        else:
            self._thread = threading.Thread(target=self._run_realtime, name='arm_sim_rt',
                                            daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._t_end is None:
            self._t_end = time.monotonic()

    def flush(self, timeout: float = 1.0) -> None:
        """Wait until subscribers acknowledged what was published (reliable QoS)."""
        from rclpy.duration import Duration
        try:
            self._pub.wait_for_all_acked(Duration(seconds=timeout))
        except Exception:  # noqa: BLE001 -- best effort at exit
            pass

    def begin(self) -> None:
        self.start()

    def finish(self) -> int:
        """After spinning: stop, log the summary, flush a finished run; the exit code."""
        self.stop()
        self.log_summary()
        self._timing.save(**self._ct.arrays())
        if rclpy.ok() and self.done:
            self.flush()
        return self.exit_code

    def log_summary(self) -> None:
        if self._summary_logged:
            return
        self._summary_logged = True
        end = self._t_end or time.monotonic()
        sim = self.plant.t
        if self._lockstep:
            begin = self._t_first_step or end
        else:
            begin = self._rt_start or end
        wall = max(end - begin, 1e-9)
        text = (f'{"finished" if self.done and self.exit_code == 0 else "stopped"}: '
                f'{self.plant.k} steps, sim time {sim:.3f} s, wall time {wall:.3f} s, '
                f'real-time factor {sim / wall:.2f}')
        if self._lockstep:
            text += f'; lockstep, {self._resends} re-sends'
        else:
            rate = self._rt_steps / wall
            mean = self._late_sum / max(self._rt_steps, 1)
            text += (f'; real time: achieved rate {rate:.1f} Hz (target {1 / self._T:.1f} Hz), '
                     f'lateness mean {mean * 1e3:.3f} ms, worst {self._worst_late * 1e3:.3f} ms, '
                     f'{self._resyncs} '
                     f'schedule resets, {self._stale} steps without a fresh command')
        if self._bad_commands:
            text += f', {self._bad_commands} bad commands dropped'
        stop_steps = self.plant.stop_steps
        if stop_steps.any():
            text += ', steps ended on an end stop: ' + ', '.join(
                f'{self._names[i]} {int(stop_steps[i])}' for i in np.flatnonzero(stop_steps))
        text += self._ct.summary()
        self.get_logger().info(text)

    def _publish_diagnostics(self) -> None:
        """One DiagnosticStatus '<node>: command timing' (nodes.command_timing.PlantTiming)."""
        msg = DiagnosticArray(status=[self._ct.status(self.get_name(), self.plant.model.name)])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


def main(args=None) -> int:
    return run_node('arm_sim', ArmSim, args)


if __name__ == '__main__':
    sys.exit(main())
