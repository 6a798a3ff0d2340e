"""smc_controller's ``~/joint_trajectory`` input: messages -> checked points -> what is due when.

`TrajectoryNode` is smc_controller's part that handles the topic (a mixin of
nodes/smc_controller.py's node): its subscription callback checks a message with
`TrajectoryInput.receive`, its state callback calls `due` / `take`; the splines and the rules
are the core's (core/control/trajectory.py). Only the node's executor thread calls in (no locking).

The subscription is raw (serialized messages, deserialized here): the lean executor
(nodes/executor.py) serves raw subscriptions in its own wait set, every pass; a typed one
without a codec would wait for rclpy's executor, which looks at the rest once a second and
took one trajectory per second (measured: 14 refused trajectories published at once were
warned about 1.0 s apart; now within 15 ms). A burst of more than the depth (10) from one
publisher can still lose its oldest, as any keep-last topic: a planner sends one at a time.

One trajectory is pending at a time: it is taken in at the first state whose stamp reaches its
``header.stamp`` (zero: the next state), and a newer message replaces a pending one. Taken in,
it replaces what is left of the running one at that state.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from ..core.params.tables import build_law
from ..core.dynamics.joint_view import joint_limits
from ..core.control.reference import SetPoint
from ..core.control.trajectory import Spline, TrajectoryError, Waypoints, set_points, waypoints
from . import lifecycle
from .controller_status import WARN_EVERY
from .motion_start import fast_log

#: depth of the ~/joint_trajectory subscription (reliable, volatile: QoSProfile's defaults)
TRAJECTORY_DEPTH = 10


@dataclass(frozen=True)
class Pending:
    """A checked trajectory waiting for its start: ``start_ns`` = header.stamp [ns], 0 = the
    next state."""

    points: Waypoints
    start_ns: int


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def duration_s(d) -> float:
    return d.sec + d.nanosec * 1e-9


class TrajectoryInput:
    """Received / refused counts, the pending trajectory and a set-point law's schedule."""

    def __init__(self):
        self.received = 0
        self.refused: dict[str, int] = {}
        self.pending: Pending | None = None
        self.schedule: list = []  # set-point laws: [(start_ns, q_d), ...] still to come
        self._warned: dict[str, float] = {}  # rule -> monotonic time of its last warning
        self._next_ns = None  # the earliest stamp at which something is due (None: nothing)

    def refuse(self, rule: str, now: float, every: float) -> bool:
        """Count a refusal; True if its rule was not warned about in the last `every` s."""
        self.refused[rule] = self.refused.get(rule, 0) + 1
        last = self._warned.get(rule)
        if last is not None and now - last < every:
            return False
        self._warned[rule] = now
        return True

    def receive(self, msg, joints, lower, upper, last_ns: int) -> Pending:
        """Check `msg` (JointTrajectory) against `joints` and the limits; raises TrajectoryError.

        `last_ns` is the stamp of the last answered state (-1: none yet): a trajectory with a
        start stamp that ends before it is refused (JTC: "ends in the past")."""
        self.received += 1
        pts = [(duration_s(p.time_from_start), p.positions, p.velocities, p.accelerations,
                p.effort) for p in msg.points]
        w = waypoints(msg.joint_names, joints, pts, lower=lower, upper=upper)
        start = stamp_ns(msg.header.stamp)
        if start and last_ns >= 0 and start + round(w.duration * 1e9) < last_ns:
            raise TrajectoryError('ends in the past', f'header.stamp {start * 1e-9:.9f} s plus '
                                  f'{w.duration:.9g} s ends before the last state, '
                                  f'{last_ns * 1e-9:.9f} s')
        return Pending(w, start)

    def accept(self, pending: Pending) -> None:
        self.pending = pending
        self._update()

    def cancel(self) -> None:
        """Forget the pending trajectory and the schedule (a new set-point motion replaces them)."""
        self.pending = None
        self.schedule = []
        self._update()

    def _update(self) -> None:
        due = [self.pending.start_ns] if self.pending is not None else []
        if self.schedule:
            due.append(self.schedule[0][0])
        self._next_ns = min(due) if due else None

    def due(self, ns: int) -> bool:
        """Something starts at the state of stamp `ns` [ns]."""
        return self._next_ns is not None and ns >= self._next_ns

    def take(self, ns: int):
        """The pending trajectory if it is due at `ns` (else None), no longer pending."""
        p = self.pending
        if p is None or ns < p.start_ns:
            return None
        self.pending = None
        self._update()
        return p

    def plan_set_points(self, p: Pending, ns: int) -> None:
        """A set-point law's schedule from `p` taken in at `ns` (core/trajectory.set_points);
        raises TrajectoryError if the law cannot take the points."""
        start = (p.start_ns - ns) * 1e-9 if p.start_ns else 0.0
        self.schedule = [(ns + round(t * 1e9), q) for t, q in set_points(p.points, start)]
        self._update()

    def next_set_point(self, ns: int):
        """The newest point of the schedule due at `ns` (those passed over are skipped), or None."""
        q = None
        while self.schedule and self.schedule[0][0] <= ns:
            q = self.schedule.pop(0)[1]
        self._update()
        return q


class TrajectoryNode:
    """smc_controller's ``~/joint_trajectory`` (a mixin of its node; module docstring).

    Uses the node's ``_active``, ``_model_cache``, ``_joints``, ``_last_ns``, ``_last_q``,
    ``_law``, ``_law_name``, ``_t0_ns``, ``_values`` and ``_begin``; gives it ``_traj`` (the
    `TrajectoryInput`), ``_reference`` (what a trajectory made the law track; None: the
    parameters'), ``_take_trajectory`` (at a state where ``_traj.due``) and
    ``_drop_trajectory`` (a new set-point motion of the parameters replaces it).
    """

    def _init_trajectory_input(self) -> None:
        self._traj = TrajectoryInput()
        self._reference = None
        self._set_point_ahead = None  # (reference, taken in) of a motion designed ahead
        # JTC's topic; reliable, volatile: what a planner's publisher offers
        self._traj_sub = self.create_subscription(JointTrajectory, '~/joint_trajectory',
                                                  self._on_trajectory,
                                                  QoSProfile(depth=TRAJECTORY_DEPTH),
                                                  raw=True)

    def _drop_trajectory(self) -> None:
        self._reference = None
        self._set_point_ahead = None
        self._traj.cancel()

    def _cancel_trajectory(self) -> None:
        """The trajectory refused at its take: the running motion and its reference go on."""
        self._traj.cancel()
        if self._set_point_ahead is not None:
            self._set_point_ahead = None
            self._drop_design()

    def _refuse_trajectory(self, rule: str, why: str) -> None:
        """Counted, and warned at most once per WARN_EVERY per rule (a planner repeating one
        bad message does not flood the log, another rule broken is still said)."""
        if self._traj.refuse(rule, time.monotonic(), WARN_EVERY):
            self.get_logger().warn(f'trajectory refused ({rule}): {why} '
                                   f'({sum(self._traj.refused.values())} refused so far)')

    def _reference_state(self, ns: int, q) -> tuple:
        """(q_d, dq_d, ddq_d) of the running motion at stamp `ns`; (q, 0, 0) before any."""
        if self._law is None or self._t0_ns is None:
            z = np.zeros(len(q))
            return q, z, z
        return self._law.reference((ns - self._t0_ns) * 1e-9)

    def _on_trajectory(self, raw: bytes) -> None:
        """A trajectory on ~/joint_trajectory: checked now, taken in at its start (docs/user-guide.md,
        Trajectories); refused with its rule, changing nothing."""
        msg = deserialize_message(raw, JointTrajectory)
        if not self._active:
            self._traj.received += 1
            self._refuse_trajectory('not active', 'the controller is not active (lifecycle '
                                    f'state {lifecycle.state_label(self)})')
            return
        model = self._model_cache[1]
        lim = joint_limits(model)
        try:
            p = self._traj.receive(msg, self._joints, lim.lower, lim.upper, self._last_ns)
            # the law must take it: a trial build (tvsl: set-points at rest; dsmc: the
            # sample-time bound of dsmc.band_max on the spline's acceleration)
            if self._law_name.startswith('tvsl'):
                set_points(p.points, 0.0)
                ref = SetPoint(p.points.positions[-1])
            else:
                q = self._last_q if self._last_q is not None else p.points.positions[0]
                ref = Spline(p.points, 0.0, self._reference_state(self._last_ns, q))
            build_law(self._values, model=model, reference=ref)
        except TrajectoryError as exc:
            self._refuse_trajectory(exc.rule, str(exc))
            return
        except ValueError as exc:
            self._refuse_trajectory('law cannot take it', str(exc))
            return
        replaced = self._traj.pending is not None
        self._traj.accept(p)
        w = p.points
        when = f'at stamp {p.start_ns * 1e-9:.9f} s' if p.start_ns else 'at the next state'
        self.get_logger().info(
            f'trajectory accepted: {len(w.times)} points over {w.duration:.6g} s '
            f'({w.interpolation}), starts {when}'
            f'{"; it replaces the one still pending" if replaced else ""}')

    def _take_trajectory(self, ns: int, q, dq) -> bool:
        """What a trajectory makes due at this state starts a new motion: the spline from the
        running reference (tracking laws), or the next point's set-point motion (tvsl); False
        while that motion is designed ahead (nodes/motion_start.py: it starts at a later
        state, and the running motion answers meanwhile)."""
        if self._traj.due(ns):
            taken = self._traj.take(ns)
            try:
                ref = self._due_reference(ns, q, taken)
            except TrajectoryError as exc:
                self._cancel_trajectory()
                self._refuse_trajectory(exc.rule, str(exc))
                return True
            if ref is not None:
                was = self._set_point_ahead
                self._set_point_ahead = (ref, taken is not None or bool(was and was[1]))
        if self._set_point_ahead is None:
            return True
        ref, taken = self._set_point_ahead
        try:
            started = self._start(ref, ns, q, dq, self._values, self._model_cache[1], ref)
        except ValueError as exc:
            self._cancel_trajectory()
            self._refuse_trajectory('law cannot take it', f'no motion starts at stamp '
                                    f'{ns * 1e-9:.6f} s: {exc}')
            return True
        if not started:
            return False
        self._set_point_ahead = None
        if taken:  # (rclpy's logger call costs the start's callback ~0.5 ms: fast_log's reason)
            fast_log(self.get_logger(), 'info', f'trajectory taken in at stamp {ns * 1e-9:.6f} s')
        return True

    def _due_reference(self, ns: int, q, p):
        """The reference of the motion due at this state (`p`: the trajectory taken in here,
        if any), or None: nothing new starts. Raises TrajectoryError."""
        if self._law_name.startswith('tvsl'):
            if p is not None:
                self._traj.plan_set_points(p, ns)
            target = self._traj.next_set_point(ns)
            return None if target is None else SetPoint(target)
        if p is None:
            return None
        start = (p.start_ns - ns) * 1e-9 if p.start_ns else 0.0
        return Spline(p.points, start, self._reference_state(ns, q))
