"""One plant step of the arm ``D q'' + C q' + G + F(q') + d(t) = u`` with ``u`` held over T.

The torque ``u`` is held constant over ``[t, t + T]`` (zero-order hold); the disturbance
``d(t)`` is evaluated at the integrator's stage times. The step is fixed-step classical RK4 on
``substeps`` equal sub-steps (default ``ceil(T / max_substep)``, ``max_substep`` = 1 ms), each
acceleration from Pinocchio's ABA.

Dry friction (Coulomb ``Fd``, static ``Fs`` of paper 001 eq. 2) is integrated as a hybrid
system, never by smoothing the sign function:

* **Sliding** joint (``q'_i != 0``): the friction sign ``s_i = sgn(q'_i)`` is frozen over a
  sub-step, so the right-hand side is smooth and RK4 keeps its order. If ``s_i q'_i`` turns
  negative at the end of a sub-step, the crossing time is located (Illinois regula falsi on
  the RK4 step length, to ``time_tol``), the state is advanced to it and ``q'_i`` set to 0.
* **At rest** (``q'_i = 0``): the joint is held (``q'_i = q''_i = 0``) and the constrained
  dynamics are solved for the other joints (``D_FF q''_F = b_F``); the friction needed to
  hold it, ``lambda_S = b_S - D_SF q''_F``, is compared with the breakaway level (``Fs`` if
  given, else ``Fd``). Within the level the joint stays stuck; above it the joint slides with
  ``s_i = sgn(lambda_i)``. With several joints above the level the one with the largest excess
  is released first and the rest re-checked (a greedy answer to the LCP). A breakaway inside
  a sub-step is located the same way as a crossing.

So a joint that reaches zero velocity either sticks exactly (``q'_i`` stays 0.0) or reverses;
there is no chattering around zero. Joints without dry friction take the plain fast path (no
event checks); with no dry friction on any joint the step is plain RK4 on ``pin.aba``.

The state at rest is recognised by ``q'_i == 0.0`` exactly, so :func:`step` is stateless: the
next call sees the stuck joints of the previous one.

The RK4 steppers are rk4.py, the friction switches and their location friction_events.py.
"""
from __future__ import annotations

import math
import weakref

import numpy as np
import pinocchio as pin

from .friction_events import SwitchEvent, locate_event, record_switches
from .rk4 import StageDisturbance, rk4, smooth_rk4, smooth_rk4_vec

__all__ = ['SwitchEvent', 'Integrator', 'step', 'DEFAULT_MAX_SUBSTEP']

DEFAULT_MAX_SUBSTEP = 1e-3
"""Default longest RK4 sub-step [s]: T = 2 ms gives 2 sub-steps."""

VECTOR_FROM = 10
"""From this many joints on, the smooth RK4's vector arithmetic is numpy's (`rk4.smooth_rk4_vec`),
below it per joint on Python floats (`rk4.smooth_rk4`): a numpy operation costs ~0.3-1 us whatever
the size, a Python float one ~0.05 us per joint, and they cross near 10 joints (measured, the
plant benchmark's joint-count rows). Both do the same IEEE operations in the same order."""


class Integrator:
    """Plant integrator for one :class:`~tvsl_control.core.dynamics.model.ArmModel`, with its options.

    Parameters
    ----------
    model : ArmModel
        The true arm (its ``friction`` is what the plant feels).
    data : pinocchio.Data, optional
        Scratch space; default a new one (an Integrator is then safe to use from one thread).
    max_substep : float
        Longest RK4 sub-step [s] when ``substeps`` is not given.
    time_tol : float
        Width [s] to which a friction switching time is located.
    max_events : int
        At most this many switches are resolved per sub-step (a guard; never reached in
        practice).

    Attributes
    ----------
    last_events : tuple of SwitchEvent
        Friction switches found in the last :meth:`step` (empty when none).
    """

    def __init__(self, model, data=None, *, max_substep: float = DEFAULT_MAX_SUBSTEP,
                 time_tol: float = 1e-12, max_events: int = 50):
        if not hasattr(model, 'pin_model') or not hasattr(model, 'friction'):
            raise TypeError(f'Integrator needs an ArmModel, got {type(model).__name__}')
        if not (max_substep > 0 and math.isfinite(max_substep)):
            raise ValueError(f'max_substep must be > 0, got {max_substep}')
        self.model = model
        self.data = model.create_data() if data is None else data
        self.max_substep = float(max_substep)
        self.time_tol = float(time_tol)
        self.max_events = int(max_events)
        self.last_events: tuple = ()
        fr = model.friction
        self._n = model.n
        self._pm = model.pin_model
        self._visc = fr.viscous if np.any(fr.viscous > 0) else None
        self._coul = fr.coulomb
        self._level = np.array(fr.breakaway, dtype=float)
        self._dry = (fr.coulomb > 0) | (self._level > 0)
        self._dryf = self._dry.astype(float)
        self._has_dry = bool(self._dry.any())
        self._all_dry = bool(self._dry.all())
        extra = None if fr.static is None else fr.static - fr.coulomb
        self._strib = None if extra is None or not np.any(extra != 0) else extra
        self._inv_eps = 1.0 / fr.stribeck_velocity
        self._needs_sym = getattr(model, '_needs_sym', True)
        self._dist_cache = None
        self._rk_cache = None
        # as Python floats, for the smooth-mode RK4 (`rk4.smooth_rk4`)
        self._visc_l = None if self._visc is None else self._visc.tolist()
        self._coul_l = self._coul.tolist()

    # ------------------------------------------------------------------ public
    def step(self, q, dq, u, t, T, disturbance=None, substeps=None):
        """Advance (q, dq) from t to t + T with u held; see :func:`step`. Records last_events."""
        events = []
        out = self._advance(self.data, q, dq, u, t, T, disturbance, substeps, events)
        self.last_events = tuple(events)
        return out

    # ------------------------------------------------------------------ core
    def _advance(self, data, q, dq, u, t, T, disturbance, substeps, events):
        n = self._n
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        u = np.asarray(u, dtype=float)
        if q.shape != (n,) or dq.shape != (n,) or u.shape != (n,):
            raise ValueError(f'q, dq, u must have shape ({n},), got {q.shape}, {dq.shape}, '
                             f'{u.shape}')
        T = float(T)
        t = float(t)
        if not (T > 0 and math.isfinite(T)):
            raise ValueError(f'T must be > 0 and finite, got {T}')
        if substeps is None:
            nsub = max(1, math.ceil(T / self.max_substep - 1e-9))
        else:
            nsub = int(substeps)
            if nsub < 1:
                raise ValueError(f'substeps must be >= 1, got {substeps}')
        h = T / nsub
        dist = None if disturbance is None else self._dist_for(disturbance, data)
        q_in, dq_in = q, dq
        if not self._has_dry:
            rk = self._smooth_rk(data, dist, u.tolist())
            for k in range(nsub):
                q, dq = rk(t + k * h, q, dq, h)
        else:
            q, dq = self._advance_dry(data, q, dq, u, t, h, nsub, dist, events)
        if q is q_in:
            q = q.copy()
        if dq is dq_in:
            dq = dq.copy()
        return q, dq

    def _dist_for(self, disturbance, data):
        """The cached d(t) of `disturbance`, kept from step to step for a `Disturbance` (a
        function of t alone) used with the same scratch `data` (one user, one thread)."""
        cached = self._dist_cache  # one read: the (disturbance, data, dist) triple stays whole
        if cached is not None and cached[0] is disturbance and cached[1] is data:
            return cached[2]
        dist = StageDisturbance(disturbance, self._n)
        if dist._joints is not None:
            self._dist_cache = (disturbance, data, dist)
        return dist

    def _smooth_rk(self, data, dist, ubl):
        """`rk4.smooth_rk4`'s stepper for (data, dist), built once and kept (its closures cost
        ~1 us a step to make), with the held torque ``ubl`` set for this mode."""
        cached = self._rk_cache  # one read, as in _dist_for
        if cached is None or cached[0] is not data or cached[1] is not dist:
            make = smooth_rk4 if self._n < VECTOR_FROM else smooth_rk4_vec
            cached = (data, dist) + make(self._pm, data, self._visc_l, dist)
            self._rk_cache = cached
        cached[3](ubl)
        return cached[2]

    def _smooth_step(self, data, u, s, dist):
        """rk(t, q, v, h) -> (q, v) after one RK4 step with the dry-friction signs ``s`` frozen."""
        pm = self._pm
        visc = self._visc
        if self._strib is None:  # the common case (eq. 49 friction): u - s coul on floats
            return self._smooth_rk(data, dist, [a - b * c for a, b, c in
                                                zip(u.tolist(), s.tolist(), self._coul_l)])
        ub = u - s * self._coul
        sse = s * self._strib
        mse = -s * self._inv_eps
        aba = pin.aba

        def acc(tt, qq, vv):
            tau = ub if visc is None else ub - visc * vv
            # the exponent is clipped at 0: the frozen-sign extension past v = 0 stays bounded
            tau = tau - sse * np.exp(np.minimum(mse * vv, 0.0))
            if dist is not None:
                tau = tau - dist(tt)
            return aba(pm, data, qq, vv, tau)
        return lambda t, q, v, h: rk4(acc, t, q, v, h)

    def _stuck_solver(self, data, u, s, S, dist):
        """(t, q, v) -> (q'', lambda_S) with the joints of mask S held at rest."""
        pm = self._pm
        visc = self._visc
        ub = u - s * self._coul
        strib = None
        if self._strib is not None:
            strib = (s * self._strib, -s * self._inv_eps)
        iS = np.flatnonzero(S)
        iF = np.flatnonzero(~S)
        lS = iS.tolist()
        lF = iF.tolist()
        nF = len(lF)
        FF = SF = None
        if nF > 2:
            FF = np.ix_(iF, iF)
            SF = np.ix_(iS, iF)
        n = self._n
        needs_sym = self._needs_sym
        zeros = np.zeros

        def solve(tt, qq, vv):
            tau = ub if visc is None else ub - visc * vv
            if strib is not None:
                tau = tau - strib[0] * np.exp(np.minimum(strib[1] * vv, 0.0))
            if dist is not None:
                tau = tau - dist(tt)
            b = tau - pin.nonLinearEffects(pm, data, qq, vv)
            if nF == 0:
                return zeros(n), b[iS]
            M = pin.crba(pm, data, qq)
            if needs_sym:
                M = np.triu(M) + np.triu(M, 1).T
            if nF <= 2:  # small free block: scalar algebra beats np.linalg.solve's overhead
                Ml = M.tolist()
                bl = b.tolist()
                ddq = [0.0] * n
                if nF == 1:
                    i = lF[0]
                    xi = bl[i] / Ml[i][i]
                    ddq[i] = xi
                    lam = [bl[k] - Ml[k][i] * xi for k in lS]
                else:
                    i, j = lF
                    a, c, o = Ml[i][i], Ml[j][j], Ml[i][j]
                    det = a * c - o * o
                    xi = (c * bl[i] - o * bl[j]) / det
                    xj = (a * bl[j] - o * bl[i]) / det
                    ddq[i] = xi
                    ddq[j] = xj
                    lam = [bl[k] - Ml[k][i] * xi - Ml[k][j] * xj for k in lS]
                return np.array(ddq), np.array(lam)
            ddq = zeros(n)
            x = np.linalg.solve(M[FF], b[iF])
            ddq[iF] = x
            return ddq, b[iS] - M[SF] @ x
        return solve, iS

    def _mode(self, data, t, q, dq, u, dist):
        """Friction mode at a state: signs s (0 for held / non-dry joints) and held mask S."""
        if self._all_dry:
            # every joint dry: s = sgn(dq) (times 1.0, exactly), and no joint rests iff all dq != 0
            s = np.sign(dq)
            if 0.0 not in dq.tolist():   # = dq.all() (NaN counts as moving), 8x cheaper
                return s, None, None
        else:
            s = np.sign(dq) * self._dryf
        zero = self._dry & (dq == 0.0)
        if not zero.any():
            return s, None, None
        S = zero
        level = self._level
        while True:
            solve, iS = self._stuck_solver(data, u, s, S, dist)
            lam = solve(t, q, dq)[1]
            excess = np.abs(lam) - level[iS]
            k = int(np.argmax(excess))
            if excess[k] <= 0.0:
                return s, S, (solve, iS)
            j = iS[k]
            S = S.copy()
            S[j] = False
            s[j] = 1.0 if lam[k] > 0 else -1.0
            if not S.any():
                return s, None, None

    def _dynamics(self, data, u, s, S, dist, solver):
        """(rk, lam_fn, iS) of a mode: rk(t, q, v, h) -> (q, v) one RK4 step, None when every
        joint is held (the state does not move); lam_fn and iS are None when no joint is held."""
        if S is None:
            return self._smooth_step(data, u, s, dist), None, None
        solve, iS = solver
        if iS.size == self._n:
            rk = None
        else:
            def acc(tt, qq, vv):
                return solve(tt, qq, vv)[0]

            def rk(t, q, v, h):
                return rk4(acc, t, q, v, h)

        def lam_fn(tt, qq, vv):
            return solve(tt, qq, vv)[1]
        return rk, lam_fn, iS

    def _advance_dry(self, data, q, dq, u, t, h, nsub, dist, events):
        s, S, solver = self._mode(data, t, q, dq, u, dist)
        if events is not None:
            record_switches(events, t, (), self._dry & (dq == 0.0), S)
        rk, lam_fn, iS = self._dynamics(data, u, s, S, dist, solver)
        sl = s.tolist()
        level = self._level
        tol = self.time_tol
        for k in range(nsub):
            tc = t + k * h
            t_end = t + (k + 1) * h
            nev = 0
            while True:
                hh = t_end - tc
                if hh <= 0.0:
                    break
                # --- one smooth sub-step in the current mode
                q1, dq1 = (q, dq) if rk is None else rk(tc, q, dq, hh)
                # --- did a sliding joint cross zero velocity, or a held joint break away?
                # (s dq1 < 0 on floats: two numpy calls and ndarray.any() cost 0.8 us)
                neg = [a * b < 0.0 for a, b in zip(sl, dq1.tolist())]
                cross = np.flatnonzero(neg) if True in neg else None
                brk = None
                if lam_fn is not None:
                    over = np.abs(lam_fn(tc + hh, q1, dq1)) > level[iS]
                    if over.any():
                        brk = np.flatnonzero(over)
                if (cross is None and brk is None) or nev >= self.max_events:
                    q, dq = q1, dq1
                    break
                nev += 1
                theta, q1, dq1 = locate_event(rk, lam_fn, tc, q, dq, hh, s,
                                         _EMPTY if cross is None else cross,
                                         None if brk is None else (iS[brk], brk, level),
                                         tol, q1, dq1)
                tc = t_end if theta >= 1.0 else tc + theta * hh
                crossed = _EMPTY
                if cross is not None:
                    crossed = cross[s[cross] * dq1[cross] <= 0.0]
                    if crossed.size:
                        dq1 = dq1.copy()
                        dq1[crossed] = 0.0
                q, dq = q1, dq1
                S_old = S
                s, S, solver = self._mode(data, tc, q, dq, u, dist)
                if events is not None:
                    record_switches(events, tc, crossed,
                            np.zeros(self._n, bool) if S_old is None else S_old, S)
                rk, lam_fn, iS = self._dynamics(data, u, s, S, dist, solver)
                sl = s.tolist()
        return q, dq


_EMPTY = np.zeros(0, dtype=np.intp)


_CACHE: 'weakref.WeakKeyDictionary' = weakref.WeakKeyDictionary()


def step(model, data, q, dq, u, t, T, disturbance=None, substeps=None):
    """Integrate the arm over one sample time with u held (zero-order hold).

    Solves ``D q'' + C q' + G + F(q') + d(t) = u`` on ``[t, t + T]``.

    Parameters
    ----------
    model : ArmModel
        The true arm with its friction.
    data : pinocchio.Data
        Scratch space from ``model.create_data()``; one per thread. ``None`` uses a shared
        per-model scratch Data (not thread-safe).
    q, dq : array_like, shape (n,)
        State at t [rad or m, rad/s or m/s]. ``dq_i == 0.0`` marks a joint at rest.
    u : array_like, shape (n,)
        Torque held over the step [N m or N]. Not checked for NaN (a NaN propagates).
    t : float
        Start time [s] (where ``disturbance`` is evaluated).
    T : float
        Sample time [s], > 0.
    disturbance : callable, optional
        ``d(t) -> (n,)`` [N m], e.g. :class:`~tvsl_control.core.sim.disturbance.Disturbance`.
    substeps : int, optional
        RK4 sub-steps; default ``ceil(T / 1 ms)``.

    Returns
    -------
    q, dq : ndarray, shape (n,)
        State at t + T (new arrays).

    See Also
    --------
    Integrator : the same with options and the list of friction switches of the last step.
    """
    integ = _CACHE.get(model)
    if integ is None:
        integ = Integrator(model)
        _CACHE[model] = integ
    return integ._advance(integ.data if data is None else data, q, dq, u, t, T, disturbance,
                          substeps, None)
