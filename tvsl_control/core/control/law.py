"""What every sliding-mode law shares: its output, the switching function, effort limits.

A law is a small object with two calls:

``law.start(t0, q, dq)``
    begins a motion at the state (q, dq) of time t0 [s] (paper 000's t = 0);
``law.step(t, q, dq) -> ControlOutput``
    the torque for the state sampled at t, held by the caller over the next sample period.

Laws hold only their own small memory (previous reference velocity, previous torque); the
caller owns time, so lockstep runs and replays are exact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design.errors import DesignError
from ..dynamics.interface import ControllerModel
from .reference import Sinusoid


@dataclass(frozen=True)
class ControlOutput:
    """One control step.

    Attributes
    ----------
    u : ndarray (n,)
        Torque (force for prismatic joints) to hold over the next period [N m or N].
    s : ndarray (n,)
        Sliding variable [rad/s].
    c : ndarray (n,)
        Slope of the switching line c_i(t) (TVSL) or lambda_i (DSMC) [1/s].
    gain : ndarray (n,)
        Switching gain applied this step: gamma_i (law 5), (D zeta)_i (law 6), eps_i(k) (DSMC),
        0 for the discrete TVSL [N m or rad/s^2, see the law].
    q_d, dq_d : ndarray (n,)
        What is tracked at t [rad, rad/s].
    saturated : ndarray (n,) of bool
        Joints whose torque was clipped to the effort limit.
    """

    u: np.ndarray
    s: np.ndarray
    c: np.ndarray
    gain: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    saturated: np.ndarray


def switching(s: np.ndarray, boundary: np.ndarray) -> np.ndarray:
    """sgn(s) where boundary_i = 0, else s_i / (|s_i| + boundary_i) (paper 001 eq. 47)."""
    return s / (np.abs(s) + boundary) if np.any(boundary) else np.sign(s)


def switching_function(boundary: np.ndarray):
    """`switching` with the boundary fixed: s -> sw(s). The laws call it every step, and
    deciding ``np.any(boundary)`` once (it costs ~1.7 us on a 3-vector) is most of its price."""
    if not np.any(boundary):
        return np.sign
    return lambda s: s / (np.abs(s) + boundary)


def model_dynamics(model: ControllerModel, data):
    """(q, dq) -> (D^(q), C^ dq + G^ + F^(dq)) of a controller's model with scratch `data`:
    its fused ``inertia_and_bias`` (one call instead of three, the same numbers)."""
    fused = model.inertia_and_bias
    return lambda q, dq: fused(q, dq, data)


def reference_lists(reference):
    """`reference` as t -> (q_d, dq_d) as lists of floats, for a law whose per-joint
    arithmetic is scalar Python; the same numbers as ``reference(t)`` bit for bit.

    For a `Sinusoid`, ``Sinusoid.__call__``'s operations per joint with ``math.sin`` /
    ``math.cos`` (numpy's float64 sin and cos give the C library's bits): ~0.5 us instead of
    ~2.4 us for its eight numpy calls on 3-vectors and two ``tolist``.
    """
    if type(reference) is not Sinusoid:
        def convert(t):
            q_d, dq_d, _ = reference(t)
            return (np.asarray(q_d, dtype=float).tolist(),
                    np.asarray(dq_d, dtype=float).tolist())
        return convert
    joints = tuple(zip(reference.frequency.tolist(), reference.phase.tolist(),
                       reference.offset.tolist(), reference.amplitude.tolist(),
                       (reference.amplitude * reference.frequency).tolist()))
    sin, cos = math.sin, math.cos

    def evaluate(t):
        q_d, dq_d = [], []
        for w, phase, offset, amp, amp_w in joints:
            arg = w * t + phase
            q_d.append(offset + amp * sin(arg))
            dq_d.append(amp_w * cos(arg))
        return q_d, dq_d
    return evaluate


def control_output(u, s, c, gain, q_d, dq_d, saturated) -> 'ControlOutput':
    """``ControlOutput(u, s, c, gain, q_d, dq_d, saturated)``, positionally."""
    return ControlOutput(u, s, c, gain, q_d, dq_d, saturated)


def per_joint(x, name: str, n: int, *, positive: bool = False, nonnegative: bool = False,
              error=DesignError) -> np.ndarray:
    """Broadcast a scalar or length-n value to a read-only (n,) array, checking its sign."""
    a = np.atleast_1d(np.asarray(x, dtype=float)).copy()
    if a.ndim != 1 or (a.size not in (1, n)):
        raise error(f'{name} has {a.size} values, expected 1 or one per joint ({n})')
    if a.size == 1:
        a = np.full(n, a[0])
    if not np.all(np.isfinite(a)):
        raise error(f'{name} = {a.tolist()} must be finite')
    if positive and np.any(a <= 0.0):
        raise error(f'{name} = {a.tolist()} must be > 0')
    if nonnegative and np.any(a < 0.0):
        raise error(f'{name} = {a.tolist()} must be >= 0')
    a.setflags(write=False)
    return a


class EffortLimit:
    """Symmetric saturation |u_i| <= limit_i; inf disables a joint's limit."""

    def __init__(self, limits, n: int):
        lim = np.full(n, np.inf) if limits is None else np.atleast_1d(
            np.asarray(limits, dtype=float))
        if lim.size == 1:
            lim = np.full(n, lim[0])
        if lim.size != n or np.any(~(lim > 0.0)):
            raise DesignError(f'effort_limits = {lim.tolist()} must be {n} values > 0 (inf: none)')
        self.limits = lim
        self.active = bool(np.any(np.isfinite(lim)))
        self._low = -lim

    def __call__(self, u: np.ndarray):
        """(u clipped to the limits, which joints were clipped); NaN stays NaN and counts as
        clipped."""
        if not self.active:
            return u, np.zeros(u.shape, dtype=bool)
        clipped = np.minimum(np.maximum(u, self._low), self.limits)
        return clipped, clipped != u
