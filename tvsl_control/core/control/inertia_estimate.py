r"""An online estimate of the inertia error for the discrete TVSL (``tvsl.inertia_estimate``).

The lumped error of a step (observer.py) is, on the controller's model D^, n^,

    w_k = u_{k-1} - n^_{k-1} - D^_{k-1} a_k,   a_k = (dq_k - dq_{k-1}) / dt,

and the plant obeys D a + n + d = u, so with n^ = n

    w_k = (D - D^) a_k + d(t) = theta r_k + d(t),   r_k = D^_{k-1} a_k,

exactly when the inertia is off by one factor, D = (1 + theta) D^ (``model_scale.inertia`` off:
D^/D = kappa, theta = 1/kappa - 1). The disturbance is smooth and the acceleration of a TVSL motion
jumps (the first command, the lines' corners), so step differences separate them:

    dw_k = theta dr_k + (d_k - d_{k-1}),   theta^ = sum_j lam^j dw_j . dr_j / sum_j lam^j |dr_j|^2,

a least-squares fit with forgetting lam over every joint at once. The law then uses
D^' = g D^, g = 1 + theta^ (clipped to `BOUNDS`), in its torque, its observer and its
prediction, so the model-error loop that limits the gains (stability.py) closes with
D^'/D -> 1. A step whose |dr|^2 is below `QUIET` of the running sum carries no information
and changes nothing (at rest the sums would otherwise forget down to the disturbance's noise);
nor does one whose |dr| is below 1 % of its own |r| (`QUIET_STEP`): while the acceleration
holds still -- the first steps of a motion, at a_max -- dw is d(t)'s step change alone, and one
such pair as the fit's first put g at its bound (paper 000, d = 2: g = 0.25 for two steps, the
torque a quarter of what it needed, 1.10 a_max in the recovery).
Measured on paper 000's example (T = 2 ms, d = 1, the law's AUTO_GAINS_ESTIMATE): g within
0.004 % of 1/kappa after 20 ms at D^/D = 2 (docs/results.md, held by test_doc_figures_results).
"""
from __future__ import annotations

import math

import numpy as np

FORGETTING = 0.98      # lam: the fit's memory is about 1 / (1 - lam) = 50 informative steps
BOUNDS = (0.25, 4.0)   # g is kept within these (D^/D from 4 down to 0.25)
QUIET = 1e-3           # a step with |dr|^2 below this share of the running sum is skipped
QUIET_STEP = 1e-4      # ... or below this share of |r|^2: |dr| under 1 % of the step's own D^ a


class InertiaScale:
    """g = D / D^ of the module docstring for one controller; ``update`` once per step."""

    __slots__ = ('g', '_num', '_den', '_prev', '_w', '_r', '_T')

    def __init__(self, sample_time: float):
        self.g = 1.0
        self._num = 0.0
        self._den = 0.0
        self._T = float(sample_time)  # T [s]: a step much longer or shorter is a gap
        self.reset()

    def reset(self) -> None:
        """Forget the last step (a gap in the states); the estimate g and its sums stay."""
        self._prev = None  # (n^, D^, dq, t) at the previous state
        self._w = None     # the last sample's w and r
        self._r = None

    def copy_from(self, other: 'InertiaScale', ratio: float = 1.0) -> None:
        """Carry on `other`'s estimate (a new motion or a retune of the same loop); `ratio` is
        other's D^ over this one's (a retune of the model's inertia). What the fit has learnt
        is D = g D^ itself, which a new D^ does not change: g becomes g ratio, and the sums are
        those of the same samples against the new D^ (r = D^ a scales by 1 / ratio). A fit with
        no sample yet has learnt nothing: g = 1, the new D^ as the user set it."""
        if other._den > 0.0:
            lo, hi = BOUNDS
            self.g = min(max(other.g * ratio, lo), hi)
            self._den = other._den / (ratio * ratio)
            self._num = other._num if ratio == 1.0 else (self.g - 1.0) * self._den
        else:
            self.g, self._num, self._den = 1.0, 0.0, 0.0

    def update(self, t: float, dq, D, n_hat, held) -> float:
        """Take the state at t [s] (dq, the model's own D^(q) and n^(q, dq), not scaled by g)
        and the torque held over the step that ended there (None: not this controller's, the
        step is skipped); returns g."""
        # (the arrays are kept as given, as the observer keeps them: the law passes its own
        # copy of dq and the D^, n^ its model returned; copies here cost ~1.5 us of a 7-joint step)
        prev = self._prev
        self._prev = (n_hat, D, dq, t)
        if prev is None or held is None:
            self._w = None
            return self.g
        n_prev, D_prev, dq_prev, t_prev = prev
        dt = t - t_prev
        if not dt > 0.0 or abs(dt - self._T) > 0.5 * self._T:
            # a clock that jumped back, or states lost: the torque held over the gap is not the
            # one torque `held` says (a lost state there hides a command change), no sample
            self._w = None
            return self.g
        r = D_prev.dot((dq - dq_prev) / dt)
        w = (np.asarray(held, dtype=float) - n_prev - r).tolist()
        r = r.tolist()
        if self._w is not None:
            # |dr|^2, |r|^2 and dw . dr in one pass on floats (four numpy calls and three
            # float() on 7-vectors cost ~3 us)
            dr2 = r2 = cross = 0.0
            for ri, rp, wi, wp in zip(r, self._r, w, self._w):
                d = ri - rp
                dr2 += d * d
                r2 += ri * ri
                cross += (wi - wp) * d
            # (a non-finite sample -- a NaN state or torque -- is skipped: in the sums it would
            # stay for good, and max/min do not clip a NaN)
            if (dr2 > QUIET * self._den and dr2 > QUIET_STEP * r2 and dr2 > 1e-12
                    and dr2 < math.inf and -math.inf < cross < math.inf):
                self._num = FORGETTING * self._num + cross
                self._den = FORGETTING * self._den + dr2
                lo, hi = BOUNDS
                self.g = min(max(1.0 + self._num / self._den, lo), hi)
        self._w, self._r = w, r
        return self.g


__all__ = ['InertiaScale', 'FORGETTING', 'BOUNDS', 'QUIET', 'QUIET_STEP']
