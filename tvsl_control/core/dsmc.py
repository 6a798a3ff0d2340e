r"""Discrete linear and terminal sliding mode with Gao's reaching law (paper 001).

With e_p = q - q_d, e_v = dq - dq_d and dX_d(k) = dq_d(k) - dq_d(k-1):

DLSMC
    surface (7)   s(k) = e_v(k) + lambda e_p(k)
    law (23)      u(k) = C^ dq + G^ + F^ + D^ (dX_d/T - lambda e_v - h s - eps(k) sw(s))
    gain (51)     eps(k) = delta_A + delta_D |-dX_d/T + lambda e_v| + h |s|
DTSMC
    surface (38)  s(k) = e_v(k) + lambda e_p(k)^p
    law (39)      u(k) = C^ dq + G^ + F^ + D^ (dX_d/T - (lambda/T) ((e_p + T e_v)^p - e_p^p)
                                                 - h s - eps(k) sw(s))
    gain (52)     eps(k) = delta_A + delta_D |-dX_d/T + (lambda/T) (e_p + T e_v)^p| + h |s|

x^p is the sign-preserving power sign(x) |x|^p: for p = p1/p2 with odd p1, p2 that is the real
odd root the paper means. With the Euler model (6) and D^ = D both laws give Gao's reaching law
(15) s(k+1) = (1 - h T) s(k) - T eps sgn(s(k)), whose band is eq. (17).
sw(s) is sgn(s), or s / (|s| + delta) with the boundary layer of eq. (47).
"""
from __future__ import annotations

import math

import numpy as np

from .design import DesignError, check_fractional_power, check_reaching_law
from .law import (ControlOutput, EffortLimit, control_output, model_dynamics, per_joint,
                  reference_lists)
from .reference import SetPoint

LAWS = ('dlsmc', 'dtsmc')


def signed_power(x: np.ndarray, p: float) -> np.ndarray:
    """sign(x) |x|^p, the real p-th power for p = odd/odd."""
    return np.sign(x) * np.abs(x) ** p


class DsmcLaw:
    """DLSMC (``terminal=False``) or DTSMC (``terminal=True``) of paper 001.

    Parameters
    ----------
    model : NominalModel or ArmModel
        The controller's estimates D^, C^, G^, F^.
    reference : callable
        t -> (q_d, dq_d, ddq_d) [rad, rad/s, rad/s^2], t since the motion start; or a set-point.
    sample_time : float
        T [s].
    lam : array_like
        lambda_i > 0 [1/s for DLSMC; rad^(1-p)/s for DTSMC].
    h : array_like
        Reaching rate h_i > 0 with 1 - h_i T > 0 [1/s].
    delta_a : array_like
        delta_A of eq. (31), per joint (the diagonal of the paper's matrix) [rad/s^2].
    delta_d : array_like
        delta_D of eq. (31), n x n or n*n row-major [-].
    p : float
        Terminal power p1/p2, odd integers, 0 < p < 1 (DTSMC only).
    boundary : array_like
        delta_i of eq. (47) [rad/s]; 0 = pure sign.
    effort_limits : array_like, optional
        |u_i| limit [N m or N].
    """

    def __init__(self, model, reference, *, sample_time: float, lam, h, delta_a, delta_d,
                 p: float = 0.6, boundary=0.0, terminal: bool = False, effort_limits=None):
        n = model.n
        self.model = model
        self.data = model.create_data()
        self.reference = reference if callable(reference) else SetPoint(reference)
        self.n = n
        self.T = float(sample_time)
        self.lam = per_joint(lam, 'dsmc.lambda', n, positive=True)
        self.h = per_joint(h, 'dsmc.h', n, positive=True)
        check_reaching_law(self.h, self.T)
        self.delta_a = per_joint(delta_a, 'dsmc.delta_a', n, nonnegative=True)
        dd = np.asarray(delta_d, dtype=float)
        if dd.size != n * n:
            raise DesignError(f'dsmc.delta_d has {dd.size} values, expected n*n = {n * n} '
                              f'(row-major)')
        if not np.all(np.isfinite(dd)) or np.any(dd < 0.0):
            raise DesignError(f'dsmc.delta_d = {dd.ravel().tolist()} must be finite and >= 0 '
                              f'(bounds on |D^-1 D - I|_ij, eq. 31)')
        self.delta_d = dd.reshape(n, n)
        self.terminal = bool(terminal)
        self.p = float(p)
        if self.terminal:
            check_fractional_power(self.p)
        self.boundary = per_joint(boundary, 'dsmc.boundary', n, nonnegative=True)
        self.saturate = EffortLimit(effort_limits, n)
        self.t0 = None
        # Per-step constants, fixed here: a retune builds a new law, it never mutates this one.
        # step() does its per-joint arithmetic on Python floats: on a 3-vector a numpy call
        # costs ~0.2-0.35 us, the same IEEE operation on floats ~0.03 us. numpy keeps what
        # would not give the same bits in Python: the power (np.power is not libm's pow) and
        # the matrix-vector products (BLAS). Hence the constants as lists of floats.
        lam_T = self.lam / self.T
        self._joints = tuple(zip(self.lam.tolist(), lam_T.tolist(), self.h.tolist(),
                                 self.delta_a.tolist(), self.boundary.tolist()))
        self._any_boundary = bool(np.any(self.boundary))
        self._dynamics = model_dynamics(model, self.data)
        self._reference = reference_lists(self.reference)

    def start(self, t0: float, q, dq, first_step: float = 0.0) -> None:
        """Begin tracking at (t0, q, dq); the first step comes at t0 + `first_step` [s] (a
        delay-compensated law answers the state d periods ahead: core/delay.py)."""
        self.t0 = float(t0)
        self._dq_d_prev = self._reference(float(first_step) - self.T)[1]

    def resume(self, old: 'DsmcLaw') -> None:
        """Carry on `old`'s motion (same t0, same previous reference velocity)."""
        if old.t0 is not None:
            self.t0, self._dq_d_prev = old.t0, old._dq_d_prev

    def step(self, t: float, q, dq, applied=None) -> ControlOutput:
        """Torque for the state (q, dq) sampled at t [s] (`applied` is not used by DSMC)."""
        if self.t0 is None:
            self.start(t, q, dq)
        # float(): a numpy scalar t would make every operation below a slow numpy-scalar one
        q_d, dq_d = self._reference(float(t) - self.t0)
        D, n_hat = self._dynamics(q, dq)
        T = self.T
        ql = (q if type(q) is np.ndarray else np.asarray(q, dtype=float)).tolist()
        dql = (dq if type(dq) is np.ndarray else np.asarray(dq, dtype=float)).tolist()
        # The expressions are those of the module docstring, evaluated in numpy's order (so the
        # same bits): e.g. |-ff + x| of eqs. (51)/(52) as |x - ff| (IEEE a - b = a + (-b)).
        e_v, ff, s, shaping, x = [], [], [], [], []
        joints = self._joints
        if self.terminal:
            e_p, y = [], []
            for qi, vi, qdi, vdi, vdi_prev in zip(ql, dql, q_d, dq_d, self._dq_d_prev):
                ep = qi - qdi
                ev = vi - vdi
                e_p.append(ep)
                e_v.append(ev)
                ff.append((vdi - vdi_prev) / T)  # dX_d(k) / T
                y.append(ep + T * ev)
            # both odd roots sign(x) |x|^p in one np.power over 2n values (np.power's bits, not
            # libm's pow); sign(x) |x|^p is copysign(|x|^p, x) as |x|^p is >= 0 or NaN, except
            # that np.sign(-0.0) is +0.0: a zero power (x = +-0 only, as p < 1) is +0.0.
            # (np.abs is fabs, as abs() of a float: one call instead of 2n.)
            mag = (np.abs(np.array(e_p + y)) ** self.p).tolist()
            copysign = math.copysign
            for (lam, lam_T, _, _, _), ep, ev, f, m_ep, m_y, yi in zip(
                    joints, e_p, e_v, ff, mag, mag[self.n:], y):
                # copysign(m, x) is m for x > 0 and -m for x < 0 (m >= 0 there); the call only
                # for what is left: x = +-0 (m = 0: +0.0) and NaN (copysign keeps its sign)
                p_ep = (m_ep if ep > 0.0 else -m_ep if ep < 0.0 else
                        copysign(m_ep, ep) if m_ep != 0.0 else 0.0)
                ahead = lam_T * (m_y if yi > 0.0 else -m_y if yi < 0.0 else
                                 copysign(m_y, yi) if m_y != 0.0 else 0.0)
                s.append(ev + lam * p_ep)
                shaping.append(ahead - lam_T * p_ep)
                x.append(abs(ahead - f))
        else:
            for (lam, _, _, _, _), qi, vi, qdi, vdi, vdi_prev in zip(
                    joints, ql, dql, q_d, dq_d, self._dq_d_prev):
                ev = vi - vdi
                f = (vdi - vdi_prev) / T  # dX_d(k) / T
                s.append(ev + lam * (qi - qdi))
                sh = lam * ev
                shaping.append(sh)
                x.append(abs(sh - f))
                ff.append(f)
        cross = self.delta_d.dot(np.array(x)).tolist()
        eps, v = [], []
        boundary = self._any_boundary
        for (_, _, h, delta_a, b), si, sh, f, c in zip(joints, s, shaping, ff, cross):
            e = delta_a + c + h * abs(si)
            if boundary:   # s / (|s| + delta) on every joint, 0/0 = NaN as numpy gives
                den = abs(si) + b
                sw = si / den if den != 0.0 else math.nan
            else:          # sgn(s) as np.sign: sgn(+-0) = +0.0, NaN stays NaN
                sw = 1.0 if si > 0.0 else (-1.0 if si < 0.0 else (0.0 if si == 0.0 else si))
            eps.append(e)
            v.append(f - sh - h * si - e * sw)
        u = n_hat + D.dot(np.array(v))
        u, sat = self.saturate(u)
        self._dq_d_prev = dq_d
        return control_output(u, np.array(s), self.lam, np.array(eps), np.array(q_d),
                              np.array(dq_d), sat)
