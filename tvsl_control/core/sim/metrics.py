"""Evaluation of a motion: ITAE (paper 000 eq. 11), peaks, monotonicity, chattering.

Everything works on sampled arrays (t, q, dq, q_d, dq_d, u) so the in-process simulator and
the bag report compute the same numbers from the same kind of data.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Acceleration is the mean over this window [s]. Sign switching makes the instantaneous
#: acceleration chatter at the sample rate; paper 000's Fig. 4 shows the smooth envelope.
ACCELERATION_WINDOW = 0.02


def itae(t: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Integral of t |e(t)| dt per joint (eq. 11), trapezoidal, t from the motion start [s]."""
    t = np.asarray(t, dtype=float)
    y = t[:, None] * np.abs(np.asarray(e, dtype=float).reshape(t.size, -1))
    dt = np.diff(t)[:, None]
    return np.sum(0.5 * dt * (y[1:] + y[:-1]), axis=0)


def windowed_acceleration(t: np.ndarray, v: np.ndarray, window: float = ACCELERATION_WINDOW):
    """Mean acceleration over [t_k, t_k + window] per joint, (v(t_k + w) - v(t_k)) / w.

    Returns the start times and an (m, n) array; samples closer than `window` to the end are
    left out. Velocities between samples are interpolated linearly.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float).reshape(t.size, -1)
    keep = t <= t[-1] - window + 1e-12
    ts = t[keep]
    ahead = np.column_stack([np.interp(ts + window, t, v[:, j]) for j in range(v.shape[1])])
    return ts, (ahead - v[keep]) / window


def largest_rise(e: np.ndarray) -> np.ndarray:
    """Largest increase of |e| after any earlier sample, per joint [rad]; 0 for a monotone fall."""
    a = np.abs(np.asarray(e, dtype=float))
    return np.max(a - np.minimum.accumulate(a, axis=0), axis=0)


@dataclass(frozen=True)
class MotionMetrics:
    """Per-joint figures of one motion (arrays of shape (n,)).

    itae [rad s^2], max_abs_velocity = max |de| [rad/s], max_abs_acceleration = max |dde|
    through `window` [rad/s^2], final_abs_error [rad], largest_rise of |e| [rad],
    max_abs_torque [N m], chattering = total variation of u [N m]; t0 and duration [s];
    rms_error = sqrt(mean e^2) over the samples and max_abs_error = max |e| [rad]: the
    tracking error of a time-varying reference (a trajectory, a sinusoid).
    """

    itae: np.ndarray
    max_abs_velocity: np.ndarray
    max_abs_acceleration: np.ndarray
    final_abs_error: np.ndarray
    largest_rise: np.ndarray
    max_abs_torque: np.ndarray
    chattering: np.ndarray
    t0: float
    duration: float
    window: float = ACCELERATION_WINDOW
    rms_error: np.ndarray | None = None
    max_abs_error: np.ndarray | None = None


class MetricsAccumulator:
    """`evaluate` for a motion that arrives in consecutive pieces (a bag read window by
    window): running sums, maxima and a short carry, so memory does not grow with the run.

    Pieces are fed in time order with `add`; `result` gives the same numbers `evaluate` gives
    on the whole motion at once (`evaluate` is this with one piece): maxima and the windowed
    acceleration bit for bit, the ITAE and the chattering sum up to the order of summation.
    A sample whose torque is NaN (not known, e.g. the last state of a bag) is left out of
    max |u| and the chattering.
    """

    def __init__(self, window: float = ACCELERATION_WINDOW, on_acceleration=None):
        self.window = float(window)
        self.on_acceleration = on_acceleration   # called with (start times, dde) as known
        self.samples = 0
        self._last = None         # (tau, t|e|, |e|, u) of the latest sample, (n,) arrays

    def add(self, tau, e, de, u=None) -> None:
        """Samples at times `tau` [s] from the motion start, errors e = q - q_d, de = dq -
        dq_d and torque u, each (m, n); `tau` continues the previous piece's, increasing."""
        tau = np.asarray(tau, dtype=float)
        m = tau.size
        if m == 0:
            return
        e = np.asarray(e, dtype=float).reshape(m, -1)
        de = np.asarray(de, dtype=float).reshape(m, -1)
        u = np.zeros(e.shape) if u is None else np.asarray(u, dtype=float).reshape(m, -1)
        a = np.abs(e)
        y = tau[:, None] * a
        au = np.abs(u)
        first = self._last is None
        if first:
            n = e.shape[1]
            self._itae = np.zeros(n)
            self._vmax = np.full(n, -np.inf)
            self._amax = np.full(n, -np.inf)
            self._umax = np.full(n, np.nan)
            self._tv = np.zeros(n)
            self._min = np.full(n, np.inf)
            self._rise = np.full(n, -np.inf)
            self._sq = np.zeros(n)
            self._emax = np.full(n, -np.inf)
            self._carry_t, self._carry_v = tau[:0], de[:0]
        else:
            lt, ly, _, lu = self._last
            y = np.vstack((ly, y))              # the trapezoid across the seam
            tau_i = np.concatenate(([lt], tau))
            u_i = np.vstack((lu, u))
        dt = np.diff(tau if first else tau_i)[:, None]
        self._itae = self._itae + np.sum(0.5 * dt * (y[1:] + y[:-1]), axis=0)
        self._tv = self._tv + np.nansum(np.abs(np.diff(u if first else u_i, axis=0)), axis=0)
        self._vmax = np.maximum(self._vmax, np.max(np.abs(de), axis=0))
        self._sq = self._sq + np.sum(e * e, axis=0)
        self._emax = np.maximum(self._emax, np.max(a, axis=0))
        self._umax = np.fmax(self._umax, np.fmax.reduce(au, axis=0))
        low = np.minimum.accumulate(np.vstack((self._min, a)), axis=0)[1:]
        self._rise = np.maximum(self._rise, np.max(a - low, axis=0))
        self._min = low[-1]
        self._last = (tau[-1], y[-1], a[-1], u[-1])
        self.samples += m
        # windowed acceleration: starts whose window ends inside what is known, now
        t = np.concatenate((self._carry_t, tau))
        v = np.vstack((self._carry_v, de))
        w = self.window
        ready = (t + w < t[-1]) & (t <= t[-1] - w + 1e-12)
        k = int(np.count_nonzero(ready))        # a prefix: t increases
        self._amax = self._peak_acceleration(t, v, k, self._amax)
        self._carry_t, self._carry_v = t[k:], v[k:]

    def _peak_acceleration(self, t, v, k, amax):
        if k == 0:
            return amax
        ts = t[:k]
        ahead = np.column_stack([np.interp(ts + self.window, t, v[:, j])
                                 for j in range(v.shape[1])])
        dde = (ahead - v[:k]) / self.window
        if self.on_acceleration is not None:
            self.on_acceleration(ts, dde)
        return np.maximum(amax, np.max(np.abs(dde), axis=0))

    def result(self, t0: float = 0.0) -> MotionMetrics:
        """The metrics of everything added so far; `t0` is the motion start's absolute time
        [s]. The starts of the last window's length are judged as the motion's end."""
        if self._last is None:
            raise ValueError('no samples added')
        t, v = self._carry_t, self._carry_v
        amax = self._amax
        if t.size:
            keep = t <= t[-1] - self.window + 1e-12     # the rule of windowed_acceleration
            amax = self._peak_acceleration(t, v, int(np.count_nonzero(keep)), amax)
        amax = np.where(amax == -np.inf, np.nan, amax)     # no start: as evaluate gives
        return MotionMetrics(
            itae=self._itae, max_abs_velocity=self._vmax, max_abs_acceleration=amax,
            final_abs_error=self._last[2], largest_rise=self._rise,
            max_abs_torque=self._umax, chattering=self._tv, t0=float(t0),
            duration=float(self._last[0]), window=self.window,
            rms_error=np.sqrt(self._sq / self.samples), max_abs_error=self._emax)


def evaluate(t, q, dq, q_d, dq_d, u=None, window: float = ACCELERATION_WINDOW) -> MotionMetrics:
    """Metrics of a sampled motion; t [s] is shifted so that the first sample is t = 0."""
    t = np.asarray(t, dtype=float)
    acc = MetricsAccumulator(window)
    acc.add(t - t[0], np.asarray(q, dtype=float) - q_d, np.asarray(dq, dtype=float) - dq_d, u)
    return acc.result(t0=float(t[0]))
