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

One law for one run and for many: :meth:`DsmcLaw.control` is written on arrays of runs (a
single run is one row, 1-D), given the model's D^ and C^ dq + G^ + F^; :meth:`DsmcLaw.step`
is one run of it on the law's own model, core/sim/batch.py calls it on B runs with each run's
model errors.
"""
from __future__ import annotations

import numpy as np

from ..design.dsmc_band import DesignError, check_fractional_power, check_reaching_law
from .law import ControlOutput, EffortLimit, control_output, model_dynamics, per_joint
from .reference import SetPoint
from ..dynamics.interface import ControllerModel

LAWS = ('dlsmc', 'dtsmc')


def signed_power(x: np.ndarray, p: float) -> np.ndarray:
    """sign(x) |x|^p, the real p-th power for p = odd/odd."""
    return np.sign(x) * np.abs(x) ** p


class DsmcLaw:
    """DLSMC (``terminal=False``) or DTSMC (``terminal=True``) of paper 001.

    Parameters
    ----------
    model : ControllerModel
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

    def __init__(self, model: ControllerModel, reference, *, sample_time: float, lam, h,
                 delta_a, delta_d, p: float = 0.6, boundary=0.0, terminal: bool = False,
                 effort_limits=None):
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
        self._lam_T = self.lam / self.T
        self._any_boundary = bool(np.any(self.boundary))
        self._dynamics = model_dynamics(model, self.data)

    def start(self, t0: float, q, dq, first_step: float = 0.0) -> None:
        """Begin tracking at (t0, q, dq); the first step comes at t0 + `first_step` [s] (a
        delay-compensated law answers the state d periods ahead: core/control/delay.py)."""
        self.t0 = float(t0)
        self._dq_d_prev = self.reference(float(first_step) - self.T)[1]

    def resume(self, old: 'DsmcLaw') -> None:
        """Carry on `old`'s motion (same t0, same previous reference velocity)."""
        if old.t0 is not None:
            self.t0, self._dq_d_prev = old.t0, old._dq_d_prev

    def step(self, t: float, q, dq, applied=None) -> ControlOutput:
        """Torque for the state (q, dq) sampled at t [s] (`applied` is not used by DSMC): one
        run, one row of :meth:`control`."""
        if self.t0 is None:
            self.start(t, q, dq)
        q_d, dq_d, _ = self.reference(float(t) - self.t0)
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        D, n_hat = self._dynamics(q, dq)
        u, s, eps = self.control(q, dq, q_d, dq_d, self._dq_d_prev, D, n_hat)
        u, sat = self.saturate(u)
        self._dq_d_prev = dq_d
        return control_output(u, s, self.lam, eps, q_d, dq_d, sat)

    def control(self, q, dq, q_d, dq_d, dq_d_prev, D, n_hat):
        """The law (module docstring) on arrays of runs, a single run being one row (1-D).

        Parameters
        ----------
        q, dq : ndarray, (..., n)
            The sampled state [rad, rad/s].
        q_d, dq_d, dq_d_prev : ndarray, (n,) or (..., n)
            The reference at this sample and dq_d at the previous one [rad, rad/s].
        D : ndarray, (n, n) or (..., n, n)
            The model's D^(q).
        n_hat : ndarray, (..., n)
            The model's C^ dq + G^ + F^(dq) [N m].

        Returns
        -------
        u, s, eps : ndarray, (..., n)
            Torque before the effort limits [N m], sliding variable [rad/s], switching gain
            eps(k) of eq. (51) / (52) [rad/s^2].
        """
        T, lam, h = self.T, self.lam, self.h
        e_p = q - q_d
        e_v = dq - dq_d
        ff = (dq_d - dq_d_prev) / T          # dX_d(k) / T
        if self.terminal:
            p_ep = signed_power(e_p, self.p)
            ahead = self._lam_T * signed_power(e_p + T * e_v, self.p)
            s = e_v + lam * p_ep
            shaping = ahead - self._lam_T * p_ep
            x = np.abs(ahead - ff)           # |-dX_d/T + (lambda/T)(e_p + T e_v)^p|
        else:
            s = e_v + lam * e_p
            shaping = lam * e_v
            x = np.abs(shaping - ff)         # |-dX_d/T + lambda e_v|
        eps = self.delta_a + _mv(self.delta_d, x) + h * np.abs(s)
        if self._any_boundary:               # eq. (47); 0/0 (s = 0, no layer) is NaN
            with np.errstate(invalid='ignore'):
                sw = s / (np.abs(s) + self.boundary)
        else:
            sw = np.sign(s)
        return n_hat + _mv(D, ff - shaping - h * s - eps * sw), s, eps


def _mv(M, x):
    """M x over runs: one run (x 1-D) ``M.dot(x)``; many, M shared (2-D) ``x @ M.T``, one per
    run (3-D) an einsum -- the products the single run and the batch used before they shared
    this law, so both keep their bits."""
    if x.ndim == 1:
        return M.dot(x)
    if M.ndim == 2:
        return x @ M.T
    return np.einsum('...ij,...j->...i', M, x)
