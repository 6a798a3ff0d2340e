r"""The lumped-error observer of the discrete-time laws (tvsl_discrete.py, fixed_line.py).

The arm obeys D q'' + n(q, dq) + d(t) = u; the controller knows D^, n^ = C^ dq + G^ + F^. Over
the step [t_{k-1}, t_k] the torque u_{k-1} was held; the nominal model says it needed
n^_{k-1} + D^_{k-1} (dq_k - dq_{k-1}) / dt, so the rest,

    w_k = u_{k-1} - n^(x_{k-1}) - D^(q_{k-1}) (dq_k - dq_{k-1}) / dt,

is the lumped error of that step: the disturbance and the model error (D - D^) q'' + n - n^
together, as a torque. It is known one step late, and the command it corrects acts later
still (d more periods with a command delay). The estimate is therefore filtered and predicted:

1. a first-order low-pass of bandwidth w_o, f_k = f_{k-1} + beta (w_k - f_{k-1}),
   beta = 1 - exp(-w_o T) (w_o = inf: beta = 1, no filter);
2. the least-squares straight line through the last m filtered samples f_k .. f_{k-m+1},
   evaluated H steps after f_k,

       w^ = sum_j h_j f_{k-j},   h_j = 1/m + (H - x_bar) (x_j - x_bar) / sum_i (x_i - x_bar)^2,
       x_j = -j,  x_bar = -(m - 1)/2,

   exact for a disturbance that changes linearly. m = 1 is the last sample as it is; m = 2,
   H = 1 the one-step extrapolation f_k + (f_k - f_{k-1}).

Both are robustness knobs: the model-error loop (D - D^) q'' of a discrete law closes through
this estimate and goes unstable at the sampling rate's Nyquist frequency first (stability.py);
the filter's gain there is beta / (2 - beta), the line's falls as 1/m (a window's bandwidth is
about 2.8 / (m T) rad/s, the -3 dB point of an m-sample average). Either slows the rejection of
d(t); the line keeps the lag zero for a ramp.
"""
from __future__ import annotations

import math

import numpy as np


def line_taps(window: int, horizon: float) -> np.ndarray:
    """h_0 .. h_{m-1} of the module docstring (h_0 weights the newest sample)."""
    m = int(window)
    if m < 1:
        raise ValueError(f'observer window = {window!r} must be >= 1 sample')
    if m == 1:
        return np.ones(1)
    x = -np.arange(m, dtype=float)
    xb = x.mean()
    return 1.0 / m + (float(horizon) - xb) * (x - xb) / np.sum((x - xb) ** 2)


class LumpedObserver:
    """w^ of the module docstring for one controller; ``update`` once per step.

    Parameters
    ----------
    sample_time : float
        T [s].
    bandwidth : float
        w_o [rad/s] of the low-pass; inf: none.
    window : int
        m: samples in the least-squares line (>= 1).
    horizon : float
        H: steps ahead of the newest sample the line is evaluated at.
    """

    __slots__ = ('T', 'bandwidth', 'beta', 'window', 'horizon', '_taps', '_prev', '_m', '_p',
                 '_buf', '_newest')

    def __init__(self, sample_time: float, bandwidth: float = math.inf, window: int = 2,
                 horizon: float = 1.0):
        self.T = float(sample_time)
        self.bandwidth = float(bandwidth)
        self.beta = 1.0 if math.isinf(self.bandwidth) else -math.expm1(-self.bandwidth * self.T)
        self.window = int(window)
        self.horizon = float(horizon)
        self._taps = {}  # history length -> taps (a motion's first steps use shorter lines)
        # The last filtered samples f_k, newest first, are rows _p .. _p + _m - 1 of _buf: each
        # sample is written twice, at row p and p + window (p counting down modulo window), so
        # the newest-first window is one contiguous block for the taps' product -- no array
        # built from a list of rows each step (~1.5 us on 7-vectors, the product the same).
        self._buf = None
        self._p = 0
        self.reset()

    def reset(self) -> None:
        """Forget everything (a gap in the states: what was held over it is not known)."""
        self._prev = None  # (n^, D^, dq, t) at the previous state
        self._m = 0        # how many filtered samples are kept (<= window)
        self._newest = None

    def _push(self, w) -> None:
        buf, m = self._buf, self.window
        if buf is None or buf.shape[1] != w.size:
            buf = self._buf = np.empty((2 * m, w.size))
        p = self._p = (self._p - 1) % m
        buf[p] = w
        buf[p + m] = w
        self._newest = w
        if self._m < m:
            self._m += 1

    def rescale(self, factor: float) -> None:
        """The controller's D^ was just multiplied by `factor` (an inertia estimate): the kept
        samples hold the old D^'s share of the lumped error, which the new D^ now carries, so
        they are forgotten; the last state's D^ is rescaled so that the next step's sample is
        one of the new model."""
        self._m = 0
        self._newest = None
        if self._prev is not None:
            n_prev, D_prev, dq_prev, t_prev = self._prev
            self._prev = (n_prev, D_prev * factor, dq_prev, t_prev)

    def samples(self) -> np.ndarray:
        """The filtered samples kept, newest first, shape (m, n) (a view: copy to keep)."""
        if not self._m:
            return np.empty((0, 0))
        return self._buf[self._p:self._p + self._m]

    def copy_from(self, other: 'LumpedObserver', shift: float = 0.0) -> None:
        """Carry on `other`'s memory (a retune keeps the samples it has); `shift` [s] is
        subtracted from its last state's time (the new motion's clock starts later)."""
        prev = other._prev
        self._prev = None if prev is None else prev[:3] + (prev[3] - shift,)
        kept = other.samples()[:self.window].copy()
        self._m = 0
        self._newest = None
        for w in kept[::-1]:  # oldest first, so the newest ends on top
            self._push(w)

    def update(self, t: float, dq, D, n_hat, held) -> np.ndarray | None:
        """Take the state at t [s] (dq, D^(q), n^(q, dq)) and the torque held over the step that
        ended there (None: not this controller's, e.g. braked: the step is skipped); returns
        the estimate for the step the coming command is held over [N m], or None while there
        is no sample."""
        prev = self._prev
        self._prev = (n_hat, D, dq, t)
        if prev is not None and held is not None:
            n_prev, D_prev, dq_prev, t_prev = prev
            dt = t - t_prev
            if not dt > 0.0:  # not a step forward (a clock that jumped back): no sample
                self._m = 0
                return None
            w = held - n_prev - D_prev.dot((dq - dq_prev) / dt)
            if abs(dt - self.T) > 0.5 * self.T:  # states were skipped: no regular history
                self._m = 0
            if self._m and self.beta != 1.0:
                f = self._newest
                w = f + self.beta * (w - f)
            self._push(w)
        return self.estimate()

    def estimate(self) -> np.ndarray | None:
        """The current estimate [N m] from the samples there are (None: none yet)."""
        m = self._m
        if not m:
            return None
        if m == 1:
            return self._newest
        taps = self._taps.get(m)
        if taps is None:
            taps = self._taps[m] = line_taps(m, self.horizon)
        p = self._p
        return taps.dot(self._buf[p:p + m])
