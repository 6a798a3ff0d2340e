r"""Joint trajectories as joint_trajectory_controller (JTC) takes them: checked points, splines.

A ``trajectory_msgs/JointTrajectory`` names its joints and gives points, each with a
``time_from_start`` t_i and positions, optionally velocities, optionally accelerations. This
module is what the controller does with one, in the semantics of ros2_controllers'
``joint_trajectory_controller/src/trajectory.cpp`` (the ``spline`` interpolation):

- `waypoints` checks the points and maps them by name onto the controller's ``joints``;
  a refused trajectory raises `TrajectoryError` naming the rule it breaks (its ``rule``: a
  short key the node counts by). The rules are JTC's ``validate_trajectory_msg`` with its
  defaults (``allow_partial_joints_goal`` false: every joint named;
  ``allow_integration_in_goal_trajectories`` false: positions required;
  ``allow_nonzero_velocity_at_trajectory_end`` false), plus finiteness and the URDF's
  position limits.
- `Spline` samples the trajectory: per segment between two points, linear when either lacks
  velocities, cubic with velocities, quintic with velocities and accelerations (JTC's
  coefficients). It starts from the state before the trajectory (the reference at the
  time it is taken in, t = 0 here) with a segment to the first point, of the degree the first
  point's fields give -- as JTC's ``state_before_traj_msg_``; if the first point's time is not
  after the take-in there is no such segment (the sample jumps onto the trajectory, as JTC).
  After the last point the last position is held at rest (its velocity is zero by the rule).
  Before t = 0 the state before is held (only a law's first finite difference looks there).
- `set_points` is what the set-point (TVSL) laws make of a trajectory: point i's motion
  starts where the segment towards it starts, t_{i-1} (the trajectory's start for i = 0).

Times here are seconds relative to the controller's motion start (the state that took the
trajectory in); the node converts stamps.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

#: JTC's tolerance on the last point's velocity (std::numeric_limits<float>::epsilon()).
END_VELOCITY_TOLERANCE = float(np.finfo(np.float32).eps)


class TrajectoryError(ValueError):
    """A trajectory breaks a rule; ``rule`` is a short key of the rule (for counters)."""

    def __init__(self, rule: str, message: str):
        super().__init__(message)
        self.rule = rule


@dataclass(frozen=True)
class Waypoints:
    """Checked points in the controller's joint order.

    Attributes
    ----------
    times : ndarray (m,)
        time_from_start t_i [s], strictly increasing, >= 0.
    positions, velocities, accelerations : ndarray (m, n)
        [rad | m, rad/s | m/s, rad/s^2 | m/s^2]; zero rows where a point gives none.
    has_velocity, has_acceleration : ndarray (m,) of bool
        Which points gave velocities (accelerations).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    has_velocity: np.ndarray
    has_acceleration: np.ndarray

    @property
    def duration(self) -> float:
        """time_from_start of the last point [s]."""
        return float(self.times[-1])

    @property
    def interpolation(self) -> str:
        """'linear', 'cubic', 'quintic' or 'mixed': the degree of the segments between points."""
        kinds = {('quintic' if a else 'cubic') if v else 'linear'
                 for v, a in zip(self.has_velocity, self.has_acceleration)}
        return kinds.pop() if len(kinds) == 1 else 'mixed'


def _field(values, name: str, i: int, n: int, *, required: bool) -> np.ndarray | None:
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        if required:
            raise TrajectoryError('positions missing', f'point {i} has no positions (they are '
                                  'required: no integration from velocities, as JTC by default)')
        return None
    if a.size != n:
        raise TrajectoryError('sizes differ', f'point {i} has {a.size} {name}, joint_names has '
                              f'{n} names')
    if not np.all(np.isfinite(a)):
        raise TrajectoryError('non-finite value', f'point {i} {name} = {a.tolist()} must be '
                              'finite')
    return a


def waypoints(joint_names, joints, points, *, lower=None, upper=None) -> Waypoints:
    """Check a trajectory's points and map them onto `joints` (module docstring: the rules).

    Parameters
    ----------
    joint_names : sequence of str
        The trajectory's joint names (any order).
    joints : sequence of str
        The controller's joints.
    points : sequence of (time_from_start, positions, velocities, accelerations, effort)
        time_from_start [s]; the arrays per point in `joint_names` order (empty: not given).
    lower, upper : array_like, optional
        Position limits per joint of `joints` [rad | m] (the URDF's; +-inf: none).

    Raises
    ------
    TrajectoryError
        The first rule broken.
    """
    names = list(joint_names)
    joints = list(joints)
    if not names:
        raise TrajectoryError('no joint names', 'joint_names is empty')
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise TrajectoryError('duplicate joint names', f'joint_names {names} names {dup} more '
                              'than once')
    unknown = [x for x in names if x not in joints]
    if unknown:
        raise TrajectoryError('unknown joints', f'joint_names {unknown} are not among the '
                              f"controller's joints {joints}")
    missing = [j for j in joints if j not in names]
    if missing:
        raise TrajectoryError('partial joints', f'joint_names lacks {missing}: a trajectory '
                              'names every joint of joints (partial goals are refused, as '
                              "joint_trajectory_controller's allow_partial_joints_goal "
                              'default false)')
    if len(points) == 0:
        raise TrajectoryError('no points', 'the trajectory has no points')
    n = len(names)
    order = [names.index(j) for j in joints]
    m = len(points)
    t = np.empty(m)
    P, V, A = np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n))
    hv, ha = np.zeros(m, dtype=bool), np.zeros(m, dtype=bool)
    for i, (tfs, pos, vel, acc, eff) in enumerate(points):
        tfs = float(tfs)
        if not math.isfinite(tfs) or tfs < 0.0:
            raise TrajectoryError('time not increasing', f'point {i} time_from_start = {tfs} s '
                                  'must be finite and >= 0')
        if i and tfs <= t[i - 1]:
            raise TrajectoryError('time not increasing', f'time_from_start is not strictly '
                                  f'increasing: point {i - 1} at {t[i - 1]:.9g} s, point {i} at '
                                  f'{tfs:.9g} s')
        t[i] = tfs
        p = _field(pos, 'positions', i, n, required=True)
        v = _field(vel, 'velocities', i, n, required=False)
        a = _field(acc, 'accelerations', i, n, required=False)
        if len(eff):
            raise TrajectoryError('effort given', f'point {i} gives effort: feed-forward effort '
                                  'is not taken (the laws compute the torque)')
        if a is not None and v is None:
            raise TrajectoryError('accelerations without velocities', f'point {i} gives '
                                  'accelerations but no velocities (quintic interpolation needs '
                                  'both)')
        P[i] = p[order]
        if v is not None:
            V[i], hv[i] = v[order], True
        if a is not None:
            A[i], ha[i] = a[order], True
    if hv[-1] and np.any(np.abs(V[-1]) > END_VELOCITY_TOLERANCE):
        j = int(np.argmax(np.abs(V[-1]) > END_VELOCITY_TOLERANCE))
        raise TrajectoryError('velocity at the end', f'the last point gives velocity '
                              f'{V[-1][j]:.9g} for {joints[j]}: a trajectory ends at rest (as '
                              "joint_trajectory_controller's allow_nonzero_velocity_at_"
                              'trajectory_end default false)')
    for bound, side, bad in ((lower, 'lower', np.less), (upper, 'upper', np.greater)):
        if bound is None:
            continue
        b = np.broadcast_to(np.asarray(bound, dtype=float), (n,))
        out = bad(P, b)
        if out.any():
            i, j = (int(k) for k in np.argwhere(out)[0])
            raise TrajectoryError('outside position limits', f'point {i} position '
                                  f'{P[i, j]:.9g} for {joints[j]} breaks its URDF {side} '
                                  f'limit {b[j]:g}')
    for x in (t, P, V, A, hv, ha):
        x.setflags(write=False)
    return Waypoints(t, P, V, A, hv, ha)


def segment_coefficients(duration: float, p0, v0, a0, p1, v1, a1, degree: str) -> np.ndarray:
    """(6, n) polynomial coefficients c_k of q(tau) = sum c_k tau^k on [0, duration].

    JTC's ``interpolate_between_points``: 'linear' (positions), 'cubic' (and velocities),
    'quintic' (and accelerations).
    """
    n = np.size(p0)
    c = np.zeros((6, n))
    T = float(duration)
    c[0] = p0
    if degree == 'linear':
        c[1] = (np.asarray(p1) - p0) / T
        return c
    c[1] = v0
    if degree == 'cubic':
        c[2] = (-3.0 * p0 + 3.0 * p1 - 2.0 * v0 * T - v1 * T) / T**2
        c[3] = (2.0 * p0 - 2.0 * p1 + v0 * T + v1 * T) / T**3
        return c
    T2 = T * T
    c[2] = 0.5 * np.asarray(a0)
    c[3] = (-20.0 * p0 + 20.0 * p1 - 3.0 * a0 * T2 + a1 * T2 - 12.0 * v0 * T
            - 8.0 * v1 * T) / (2.0 * T**3)
    c[4] = (30.0 * p0 - 30.0 * p1 + 3.0 * a0 * T2 - 2.0 * a1 * T2 + 16.0 * v0 * T
            + 14.0 * v1 * T) / (2.0 * T**4)
    c[5] = (-12.0 * p0 + 12.0 * p1 - a0 * T2 + a1 * T2 - 6.0 * v0 * T
            - 6.0 * v1 * T) / (2.0 * T**5)
    return c


def _degree(has_v: bool, has_a: bool) -> str:
    return ('quintic' if has_a else 'cubic') if has_v else 'linear'


class Spline:
    """t -> (q_d, dq_d, ddq_d) along a trajectory (module docstring), t [s] since take-in.

    Parameters
    ----------
    points : Waypoints
    start : float
        When the trajectory's time_from_start 0 is, relative to the take-in [s] (0: now;
        > 0: a stamp in the future; < 0: one in the past).
    before : (q, dq, ddq)
        The reference state at the take-in (t = 0) [rad, rad/s, rad/s^2].
    """

    def __init__(self, points: Waypoints, start: float, before):
        self.points = points
        self.start = float(start)
        n = points.positions.shape[1]
        qb, vb, ab = (np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy() for x in before)
        self.before = (qb, vb, ab)
        knots = self.start + points.times
        segs = []  # (t_a, t_b, coefficients)
        if knots[0] > 0.0:
            segs.append((0.0, float(knots[0]), segment_coefficients(
                knots[0], qb, vb, ab, points.positions[0], points.velocities[0],
                points.accelerations[0], _degree(points.has_velocity[0],
                                                 points.has_acceleration[0]))))
        for i in range(len(knots) - 1):
            deg = _degree(points.has_velocity[i] and points.has_velocity[i + 1],
                          points.has_acceleration[i] and points.has_acceleration[i + 1])
            segs.append((float(knots[i]), float(knots[i + 1]), segment_coefficients(
                knots[i + 1] - knots[i], points.positions[i], points.velocities[i],
                points.accelerations[i], points.positions[i + 1], points.velocities[i + 1],
                points.accelerations[i + 1], deg)))
        self._starts = [s[0] for s in segs]
        self._segs = segs
        self.end = float(knots[-1])
        self._hold = (points.positions[-1].copy(), np.zeros(n), np.zeros(n))
        for x in (*self.before, *self._hold):
            x.setflags(write=False)
        self.n = n

    def __call__(self, t: float):
        """(q_d, dq_d, ddq_d) at t [s] since the take-in."""
        t = float(t)
        if t < 0.0:
            return self.before
        if t >= self.end:
            return self._hold
        k = bisect.bisect_right(self._starts, t) - 1  # >= 0: a segment starts at or before 0
        t_a, _, c = self._segs[k]
        x = t - t_a
        q = ((((c[5] * x + c[4]) * x + c[3]) * x + c[2]) * x + c[1]) * x + c[0]
        dq = (((5.0 * c[5] * x + 4.0 * c[4]) * x + 3.0 * c[3]) * x + 2.0 * c[2]) * x + c[1]
        ddq = ((20.0 * c[5] * x + 12.0 * c[4]) * x + 6.0 * c[3]) * x + 2.0 * c[2]
        return q, dq, ddq


    def peak_acceleration(self, samples: int = 64) -> np.ndarray:
        """max |ddq_d| per joint over the segments [rad/s^2] (each sampled at `samples` + 1
        evenly spaced times, its ends included: exact for the linear and cubic ones, whose
        acceleration is constant or linear in time)."""
        peak = np.zeros(self.n)
        for t_a, t_b, c in self._segs:
            x = np.linspace(0.0, t_b - t_a, samples + 1)[:, None]
            ddq = ((20.0 * c[5] * x + 12.0 * c[4]) * x + 6.0 * c[3]) * x + 2.0 * c[2]
            peak = np.maximum(peak, np.abs(ddq).max(axis=0))
        return peak


def set_points(points: Waypoints, start: float) -> tuple[tuple[float, np.ndarray], ...]:
    """What a set-point (TVSL) law makes of a trajectory: ((t_start, q_d), ...) per point.

    Point i's motion starts at ``start + t_{i-1}`` (``start`` for the first): where the segment
    towards it starts, the time the planner gives for going there. The law's own ITAE-optimal
    timing (paper 000 section 3) then decides how the arm converges; it does not arrive at
    t_i. A motion started before the previous one converged passes through the moving state
    (core/design/moving_start.py).

    Raises
    ------
    TrajectoryError
        A point gives a nonzero velocity or acceleration: a set-point law comes to rest at
        every point.
    """
    for i in range(len(points.times)):
        for name, has, arr in (('velocity', points.has_velocity, points.velocities),
                               ('acceleration', points.has_acceleration, points.accelerations)):
            if has[i] and np.any(arr[i] != 0.0):
                raise TrajectoryError('law cannot take it', f'point {i} gives a nonzero {name}: '
                                      'the tvsl laws drive set-points, coming to rest at every '
                                      'point (give positions only, or zero velocities)')
    starts = np.concatenate(([0.0], points.times[:-1])) + float(start)
    return tuple((float(s), points.positions[i]) for i, s in enumerate(starts))
