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


def total_variation(u: np.ndarray) -> np.ndarray:
    """Sum of |u(k+1) - u(k)| per joint: the chattering index [N m]."""
    return np.sum(np.abs(np.diff(np.asarray(u, dtype=float), axis=0)), axis=0)


@dataclass(frozen=True)
class MotionMetrics:
    """Per-joint figures of one motion (arrays of shape (n,)).

    itae [rad s^2], max_abs_velocity = max |de| [rad/s], max_abs_acceleration = max |dde|
    through `window` [rad/s^2], final_abs_error [rad], largest_rise of |e| [rad],
    max_abs_torque [N m], chattering = total variation of u [N m]; t0 and duration [s].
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


def evaluate(t, q, dq, q_d, dq_d, u=None, window: float = ACCELERATION_WINDOW) -> MotionMetrics:
    """Metrics of a sampled motion; t [s] is shifted so that the first sample is t = 0."""
    t = np.asarray(t, dtype=float)
    tau = t - t[0]
    e = np.asarray(q, dtype=float) - q_d
    de = np.asarray(dq, dtype=float) - dq_d
    _, dde = windowed_acceleration(tau, de, window)
    n = e.shape[1]
    u = np.zeros((t.size, n)) if u is None else np.asarray(u, dtype=float)
    return MotionMetrics(
        itae=itae(tau, e),
        max_abs_velocity=np.max(np.abs(de), axis=0),
        max_abs_acceleration=np.max(np.abs(dde), axis=0) if dde.size else np.full(n, np.nan),
        final_abs_error=np.abs(e[-1]),
        largest_rise=largest_rise(e),
        max_abs_torque=np.max(np.abs(u), axis=0),
        chattering=total_variation(u),
        t0=float(t[0]),
        duration=float(tau[-1]),
        window=window,
    )
