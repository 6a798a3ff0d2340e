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
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .disturbance import Disturbance

__all__ = ['SwitchEvent', 'Integrator', 'step', 'rk4', 'DEFAULT_MAX_SUBSTEP']

DEFAULT_MAX_SUBSTEP = 1e-3
"""Default longest RK4 sub-step [s]: T = 2 ms gives 2 sub-steps."""

VECTOR_FROM = 10
"""From this many joints on, the smooth RK4's vector arithmetic is numpy's (`_smooth_rk4_vec`),
below it per joint on Python floats (`_smooth_rk4`): a numpy operation costs ~0.3-1 us whatever
the size, a Python float one ~0.05 us per joint, and they cross near 10 joints (measured, the
plant benchmark's joint-count rows). Both do the same IEEE operations in the same order."""


@dataclass(frozen=True)
class SwitchEvent:
    """A friction mode change found inside a step.

    t : float
        Time of the event [s].
    joint : int
        Joint index.
    kind : str
        'stick' (velocity reached zero and the joint is held), 'reverse' (velocity reached zero
        and the joint slides on the other way), 'breakaway' (a held joint starts to slide).
    """

    t: float
    joint: int
    kind: str


class _Dist:
    """d(t) with a one-entry cache (RK4 asks twice for t + h/2, and the next step's first stage
    time is usually this step's last: (k + 1) T == k T + T for ~70 % of k).

    ``values(t)`` is d(t) as a list of n floats (for `_smooth_rk4`), ``dist(t)`` the array. A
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
        # as Python floats, for the smooth-mode RK4 (`_smooth_rk4`)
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
        cached = self._dist_cache  # one read: the (disturbance, data, _Dist) triple stays whole
        if cached is not None and cached[0] is disturbance and cached[1] is data:
            return cached[2]
        dist = _Dist(disturbance, self._n)
        if dist._joints is not None:
            self._dist_cache = (disturbance, data, dist)
        return dist

    def _smooth_rk(self, data, dist, ubl):
        """`_smooth_rk4`'s stepper for (data, dist), built once and kept (its closures cost
        ~1 us a step to make), with the held torque ``ubl`` set for this mode."""
        cached = self._rk_cache  # one read, as in _dist_for
        if cached is None or cached[0] is not data or cached[1] is not dist:
            make = _smooth_rk4 if self._n < VECTOR_FROM else _smooth_rk4_vec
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
            _record(events, t, (), self._dry & (dq == 0.0), S)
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
                theta, q1, dq1 = _locate(rk, lam_fn, tc, q, dq, hh, s,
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
                    _record(events, tc, crossed,
                            np.zeros(self._n, bool) if S_old is None else S_old, S)
                rk, lam_fn, iS = self._dynamics(data, u, s, S, dist, solver)
                sl = s.tolist()
        return q, dq


_EMPTY = np.zeros(0, dtype=np.intp)


def _record(events, t, crossed, was_held, S_new):
    """Append the SwitchEvents of a mode change at time t."""
    held = np.zeros(was_held.shape, bool) if S_new is None else S_new
    for j in crossed:
        events.append(SwitchEvent(float(t), int(j), 'stick' if held[j] else 'reverse'))
    for j in np.flatnonzero(was_held & ~held):
        if j not in crossed:
            events.append(SwitchEvent(float(t), int(j), 'breakaway'))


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


def _smooth_rk4(pm, data, viscl, dist):
    """(rk, set_ub): rk(t, q, v, h) -> (q, v) is `rk4` of q'' = ABA(q, v, ub - visc v - d(t)),
    the smooth mode (dry-friction signs frozen into ``ub``, no Stribeck term; ``viscl``,
    ``dist`` may be None), with its vector arithmetic on Python floats per joint; set_ub(ubl)
    sets ub (``ubl``, ``viscl``: lists).

    The same operations in the same order as `rk4` with that acceleration, so the same bits;
    only ABA's arguments become arrays. On 3-vectors a numpy operation costs ~0.25 us and RK4
    has 36 of them (stage torques included); one loop per stage costs less than that.
    The first stage is kept for the last (t, q, v): `_locate` steps again and again from the
    same state with other lengths.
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


def _smooth_rk4_vec(pm, data, viscl, dist):
    """`_smooth_rk4` with its vector arithmetic in numpy, for many joints (:data:`VECTOR_FROM`).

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


def _locate(rk, lam_fn, t0, q0, v0, h, s, cross, brk, tol, q1, v1):
    """Earliest theta in (0, 1] at which an event function changes sign.

    Event functions: ``s_j v_j`` for the joints in ``cross`` and ``level_j - |lambda_j|`` for the
    held joints in ``brk``; all are >= 0 at theta = 0 and one is < 0 at theta = 1. Illinois
    regula falsi on the RK4 step length (bisection when it stalls), to ``tol`` seconds. Returns
    theta and the state at it, on the crossed side (event function <= 0).
    """
    def stepper(hx):
        return (q0, v0) if rk is None else rk(t0, q0, v0, hx)

    # one crossing joint is the rule: its s_j v_j on floats (4 numpy calls less per evaluation)
    single = cross.size == 1
    if single:
        j_c = int(cross[0])
        s_c = float(s[j_c])

    def g(theta, qq, vv):
        vals = []
        if single:
            vals.append(s_c * float(vv[j_c]))
        elif cross.size:
            vals.append(np.min(s[cross] * vv[cross]))
        if brk is not None:
            _, kk, level = brk
            lam = lam_fn(t0 + theta * h, qq, vv)
            vals.append(np.min(level[brk[0]] - np.abs(lam[kk])))
        return min(vals)

    a, ga = 0.0, g(0.0, q0, v0)
    b, gb = 1.0, g(1.0, q1, v1)
    qb, vb = q1, v1
    if gb >= 0.0:  # nothing crossed after all (cannot happen: callers pass a crossing)
        return 1.0, q1, v1
    if ga <= 0.0:
        # an event function starts at zero (a joint just released from rest): find a point
        # where all are positive before bracketing, else take the event at the start
        found = False
        c = 0.5
        for _ in range(40):
            qc, vc = stepper(c * h)
            gc = g(c, qc, vc)
            if gc > 0.0:
                a, ga, found = c, gc, True
                break
            b, gb, qb, vb = c, gc, qc, vc
            c *= 0.5
        if not found:
            return b, qb, vb
    side = 0
    for _ in range(100):
        if (b - a) * h <= tol:
            break
        c = b - gb * (b - a) / (gb - ga)
        lo, hi = a + 0.01 * (b - a), b - 0.01 * (b - a)
        if not (lo < c < hi):
            if (b - a) * h > 1e3 * tol:
                c = min(max(c, lo), hi)
            if not (a < c < b):
                c = 0.5 * (a + b)
        qc, vc = stepper(c * h)
        gc = g(c, qc, vc)
        if gc <= 0.0:
            b, gb, qb, vb = c, gc, qc, vc
            if side == -1:
                ga *= 0.5
            side = -1
        else:
            a, ga = c, gc
            if side == 1:
                gb *= 0.5
            side = 1
        if gc == 0.0:
            break
    return b, qb, vb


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
