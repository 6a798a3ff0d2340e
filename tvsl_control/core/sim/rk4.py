"""The RK4 steppers of the plant's smooth mode (the dry-friction signs frozen over a sub-step).

`rk4` is one classical RK4 step of q' = v, v' = acc(t, q, v) (the batch plant's too);
`smooth_rk4` and `smooth_rk4_vec` are that step on q'' = ABA(q, v, u - visc v - d(t)) with the
vector arithmetic on Python floats per joint or in numpy (the same bits; integrate.VECTOR_FROM
picks one); `StageDisturbance` is d(t) at the stage times, cached. The hybrid stick/slip step
that uses them is integrate.py.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .disturbance import Disturbance

__all__ = ['StageDisturbance', 'rk4', 'smooth_rk4', 'smooth_rk4_vec']


class StageDisturbance:
    """d(t) with a one-entry cache (RK4 asks twice for t + h/2, and the next step's first stage
    time is usually this step's last: (k + 1) T == k T + T for ~70 % of k).

    ``values(t)`` is d(t) as a list of n floats (for `smooth_rk4`), ``dist(t)`` the array. A
    :class:`Disturbance` is evaluated here with its own formula, ``A cos(w t + phi)``, per
    joint on Python floats (numpy's float64 cos is the C library's: the same bits), instead of
    four numpy calls on 3-vectors and the call layers.
    """

    __slots__ = ('f', 'n', 't', 'v', 'l', '_joints')

    def __init__(self, f, n):
        self.f = f
        self.n = n
        self.t = None
        self.v = self.l = None
        self._joints = None
        if type(f) is Disturbance:
            # broadcast as `u - d(t)` would, and fail the same way for a wrong size
            self._joints = tuple(zip(*(np.broadcast_to(x, (n,)).tolist()
                                       for x in (f.amplitude, f.frequency, f.phase))))

    def values(self, t):
        if t != self.t:
            if self._joints is not None:
                cos = math.cos
                self.l = [a * cos(w * t + p) for a, w, p in self._joints]
                self.v = None
            else:
                self.v = np.asarray(self.f(t), dtype=float)
                self.l = np.broadcast_to(self.v, (self.n,)).tolist()
            self.t = t
        return self.l

    def __call__(self, t):
        lst = self.values(t)
        if self.v is None:
            self.v = np.array(lst)
        return self.v


def rk4(acc, t, q, v, h):
    """One classical RK4 step of q' = v, v' = acc(t, q, v)."""
    h2 = 0.5 * h
    k1 = acc(t, q, v)
    v2 = v + h2 * k1
    k2 = acc(t + h2, q + h2 * v, v2)
    v3 = v + h2 * k2
    k3 = acc(t + h2, q + h2 * v2, v3)
    v4 = v + h * k3
    k4 = acc(t + h, q + h * v3, v4)
    h6 = h / 6.0
    return q + h6 * (v + 2.0 * (v2 + v3) + v4), v + h6 * (k1 + 2.0 * (k2 + k3) + k4)


def smooth_rk4(pm, data, viscl, dist):
    """(rk, set_ub): rk(t, q, v, h) -> (q, v) is `rk4` of q'' = ABA(q, v, ub - visc v - d(t)),
    the smooth mode (dry-friction signs frozen into ``ub``, no Stribeck term; ``viscl``,
    ``dist`` may be None), with its vector arithmetic on Python floats per joint; set_ub(ubl)
    sets ub (``ubl``, ``viscl``: lists).

    The same operations in the same order as `rk4` with that acceleration, so the same bits;
    only ABA's arguments become arrays. On 3-vectors a numpy operation costs ~0.25 us and RK4
    has 36 of them (stage torques included); one loop per stage costs less than that.
    The first stage is kept for the last (t, q, v): `friction_events.locate_event` steps again
    and again from the same state with other lengths.
    """
    aba, arr = pin.aba, np.array
    zeros = [0.0] * pm.nv
    # no disturbance is d = 0 exactly (x - 0.0 is x, -0.0 and NaN included); no viscous term
    # keeps its own expression (0 * v is not 0 for an infinite v)
    dvals = dist.values if dist is not None else (lambda tt: zeros)
    visc = zeros if viscl is None else viscl
    has_visc = viscl is not None
    first = [None] * 6   # t, q, v (the arrays) -> ql, vl, k1
    held = [zeros]       # ub

    def set_ub(ubl):
        held[0] = ubl
        first[1] = None  # the kept first stage was for another torque

    def stage(c, ql, vq, vl, kp, dl, ubl):
        """ABA's arguments q + c vq, v + c kp and ub - visc (v + c kp) - d, as lists."""
        qs, vs, ts = [], [], []
        for a, bq, b, k, u, f, d in zip(ql, vq, vl, kp, ubl, visc, dl):
            w = b + c * k
            qs.append(a + c * bq)
            vs.append(w)
            ts.append(u - f * w - d if has_visc else u - d)
        return qs, vs, ts

    def rk(t, q, v, h):
        h2 = 0.5 * h
        th2 = t + h2
        ubl = held[0]
        if first[1] is q and first[2] is v and first[0] == t:  # (never written in place here)
            ql, vl, k1 = first[3], first[4], first[5]
        else:
            ql, vl = q.tolist(), v.tolist()
            dl = dvals(t)
            tau = ([u - f * b - d for u, f, b, d in zip(ubl, visc, vl, dl)] if has_visc else
                   [u - d for u, d in zip(ubl, dl)])
            k1 = aba(pm, data, q, v, arr(tau)).tolist()
            first[:] = t, q, v, ql, vl, k1
        q2, v2, tau = stage(h2, ql, vl, vl, k1, dvals(th2), ubl)
        k2 = aba(pm, data, arr(q2), arr(v2), arr(tau)).tolist()
        q3, v3, tau = stage(h2, ql, v2, vl, k2, dvals(th2), ubl)
        k3 = aba(pm, data, arr(q3), arr(v3), arr(tau)).tolist()
        q4, v4, tau = stage(h, ql, v3, vl, k3, dvals(t + h), ubl)
        k4 = aba(pm, data, arr(q4), arr(v4), arr(tau)).tolist()
        h6 = h / 6.0
        q1, v1 = [], []
        for a, b, b2, b3, b4, c1, c2, c3, c4 in zip(ql, vl, v2, v3, v4, k1, k2, k3, k4):
            q1.append(a + h6 * (b + 2.0 * (b2 + b3) + b4))
            v1.append(b + h6 * (c1 + 2.0 * (c2 + c3) + c4))
        return arr(q1), arr(v1)
    return rk, set_ub


def smooth_rk4_vec(pm, data, viscl, dist):
    """`smooth_rk4` with its vector arithmetic in numpy, for many joints (integrate.VECTOR_FROM).

    The same operations in the same order, element by element (numpy's float64 +, -, * are
    the IEEE ones, one rounding each, no fused multiply-add), so the same bits: only the cost
    changes, ~13 numpy calls per stage instead of ~7 Python float operations per joint.
    """
    aba = pin.aba
    visc = None if viscl is None else np.array(viscl, dtype=float)
    dvals = None if dist is None else dist   # dist(t): the array of d(t)
    first = [None] * 4   # t, q, v -> k1
    held = [None]        # ub

    def set_ub(ubl):
        held[0] = np.array(ubl, dtype=float)
        first[1] = None

    def torque(ub, w, t):
        tau = ub - visc * w if visc is not None else ub
        return tau - dvals(t) if dvals is not None else tau

    def rk(t, q, v, h):
        h2 = 0.5 * h
        th2 = t + h2
        ub = held[0]
        if first[1] is q and first[2] is v and first[0] == t:
            k1 = first[3]
        else:
            k1 = aba(pm, data, q, v, torque(ub, v, t))  # (a new array: eigenpy copies ddq)
            first[:] = t, q, v, k1
        v2 = v + h2 * k1
        k2 = aba(pm, data, q + h2 * v, v2, torque(ub, v2, th2))
        v3 = v + h2 * k2
        k3 = aba(pm, data, q + h2 * v2, v3, torque(ub, v3, th2))
        v4 = v + h * k3
        k4 = aba(pm, data, q + h * v3, v4, torque(ub, v4, t + h))
        h6 = h / 6.0
        return q + h6 * (v + 2.0 * (v2 + v3) + v4), v + h6 * (k1 + 2.0 * (k2 + k3) + k4)
    return rk, set_ub
