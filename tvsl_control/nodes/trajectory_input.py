"""smc_controller's ``~/joint_trajectory`` input: messages -> checked points -> what is due when.

The node (nodes/smc_controller.py) calls `TrajectoryInput.receive` from its subscription
callback and `due` / `take` from its state callback; the splines and the rules are the core's
(core/trajectory.py). Only this node's executor thread calls in (no locking).

One trajectory is pending at a time: it is taken in at the first state whose stamp reaches its
``header.stamp`` (zero: the next state), and a newer message replaces a pending one. Taken in,
it replaces what is left of the running one at that state.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..core.trajectory import TrajectoryError, Waypoints, set_points, waypoints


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
