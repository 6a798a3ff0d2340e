r"""Vectorised batch simulation: many closed-loop runs of one law, stepped together with numpy.

Paper 001 asks how DLSMC / DTSMC behave under model errors and disturbances; a Monte Carlo of
that question is a thousand runs of the same loop with other numbers. One run at a time
(:func:`tvsl_control.core.sim.simulate`) costs ~45 us of Python per step, almost all of it
numpy's per-call overhead on 3-vectors. Here every quantity carries a leading batch axis
``(B, n)``, so one numpy call serves all B runs and the per-run cost falls by two orders of
magnitude.

Each run has its own

* controller model errors ``D^ = a D, C^ = b C, G^ = c G, F^ = f F`` (``scale``, shape (B, 4)),
  and its own nominal friction (``nominal_viscous``, ``nominal_coulomb``);
* plant friction of eq. 49 (``viscous``, ``coulomb``, shape (B, n));
* disturbance ``d_i = A_i cos(w_i t + phi_i)`` (``amplitude``, ``frequency``, ``phase``);
* initial state ``q0``, ``dq0``.

The law (DLSMC or DTSMC, every gain), the reference, T and the plant's arm are shared.

Same equations as the single run
--------------------------------
The law is :class:`tvsl_control.core.dsmc.DsmcLaw` (eqs. 7/23/51 and 38/39/52) written over the
batch axis, and the plant is the same sampled loop: u held over T, classical RK4 on
``substeps`` equal sub-steps, the disturbance at the stage times. D, C, G come from the closed
forms of :mod:`tvsl_control.core.closed_form` (which the tests hold against Pinocchio to
1e-9; in practice they agree to rounding), the forward dynamics from an unpivoted symmetric
elimination (D is SPD).

Dry friction is the same hybrid model as :mod:`tvsl_control.core.integrate`: the signs are
frozen over a sub-step; a sliding joint whose ``s_i q'_i`` turns negative has its crossing
time located (Illinois regula falsi on the RK4 step length, to ``time_tol``), is set to
``q'_i = 0`` there and the mode is re-decided; a joint at rest is held while the force needed
to hold it stays within the Coulomb level, and released (largest excess first) above it,
with its breakaway inside a sub-step located the same way. The runs that have an event in a
sub-step are handled as a sub-batch, so the rest pay nothing. Not supported (ValueError):
static friction / Stribeck (not a parameter of the nodes either), TVSL laws, URDF arms.

Agreement with the single run (test/test_batch.py): the same settings give the same
trajectories, friction events included, to rounding: ~1e-14 rad in q for DLSMC, ~1e-11 for
DTSMC (its |e|^p magnifies rounding near e = 0), over 1000 steps.

Cost: 1000 runs of 10 s at T = 2 ms, substeps = 1, take ~8-10 s on the 2-core benchmark
machine, against ~230 s for the single-run loop (BENCHMARKS.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .closed_form import ClosedFormArm, closed_form_arm
from .dsmc import DsmcLaw
from .integrate import _rk4  # the single run's RK4 (h a float or (B, 1)): one order of operations

__all__ = ['BatchResult', 'simulate_batch', 'batch_from_scenario', 'monte_carlo_inputs',
           'RECORDABLE']

RECORDABLE = ('q', 'dq', 'u', 's', 'gain')
"""Per-step fields that can be recorded (each costs N * B * n * 8 bytes)."""


@dataclass(frozen=True)
class BatchResult:
    """B closed-loop runs sampled at t_k = k T.

    t : (N,) [s]; ``fields[name]``: (N, B, n) for each recorded name of `RECORDABLE`;
    q_d, dq_d : (N, n) (shared reference). Summaries, (B, n), over the samples with
    t >= ``summary_from``: ``rms_error`` (of q - q_d), ``max_abs_s``; ``max_abs_u`` over the
    whole run; ``final_error`` = |q - q_d| at the last sample. ``events``: friction mode
    changes located (all runs).
    """

    t: np.ndarray
    fields: dict
    q_d: np.ndarray
    dq_d: np.ndarray
    rms_error: np.ndarray
    max_abs_s: np.ndarray
    max_abs_u: np.ndarray
    final_error: np.ndarray
    summary_from: float
    events: int

    @property
    def runs(self) -> int:
        return self.rms_error.shape[0]

    def run(self, i: int) -> dict:
        """The recorded fields of run i, each (N, n)."""
        return {k: v[:, i] for k, v in self.fields.items()}


# ============================================================== inputs

def _per_run(x, B, n, what):
    """x broadcast to a fresh (B, n) float array."""
    try:
        a = np.broadcast_to(np.asarray(x, dtype=float), (B, n))
    except ValueError:
        raise ValueError(f'{what} must broadcast to (runs, joints) = ({B}, {n}), '
                         f'got shape {np.shape(x)}') from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{what} must be finite')
    return np.array(a)


def _runs_of(*arrays) -> int:
    B = 1
    for a in arrays:
        if a is None:
            continue
        a = np.asarray(a)
        if a.ndim == 2 and a.shape[0] != 1:
            if B != 1 and a.shape[0] != B:
                raise ValueError(f'per-run inputs disagree on the number of runs '
                                 f'({B} vs {a.shape[0]})')
            B = a.shape[0]
    return B


def monte_carlo_inputs(runs: int, n: int = 3, seed: int = 0) -> dict:
    """Per-run inputs for a Monte Carlo of paper 001's section 5 around its nominal case.

    Model-error factors a, b, c, f uniform in [0.85, 1.0], [0.7, 1.0], [0.8, 1.0], [0.85, 1.0]
    (the paper's 0.95 / 0.8 / 0.9 / 0.95 are inside); disturbance amplitude uniform in
    [0, 0.4] N m, frequency in [1, 6] rad/s, phase in [-pi, pi]; plant friction viscous in
    [10, 14], Coulomb in [0.1, 0.3] (eq. 49: 12 and 0.2). Keyword arguments of
    `simulate_batch` / `batch_from_scenario`.
    """
    rng = np.random.default_rng(seed)
    lo = np.array([0.85, 0.7, 0.8, 0.85])
    return dict(
        scale=lo + (1.0 - lo) * rng.random((runs, 4)),
        amplitude=rng.uniform(0.0, 0.4, (runs, n)),
        frequency=rng.uniform(1.0, 6.0, (runs, n)),
        phase=rng.uniform(-math.pi, math.pi, (runs, n)),
        viscous=rng.uniform(10.0, 14.0, (runs, n)),
        coulomb=rng.uniform(0.1, 0.3, (runs, n)),
    )


# ============================================================== numerics

def _solve_spd(M, b, zero=None):
    """x with M x = b for a batch of small SPD matrices M (..., n, n): Gaussian elimination
    without pivoting (SPD needs none), unrolled over n, skipping the entries that `zero`
    (n, n) bool marks as structurally zero (the SCARA's D13 = D23 = 0: 12 products instead
    of 28). np.linalg.solve costs ~115 us for 1000 3x3 systems, this ~25 us."""
    n = b.shape[-1]
    A = [[None if zero is not None and zero[i, j] else M[..., i, j] for j in range(n)]
         for i in range(n)]
    x = [b[..., i] for i in range(n)]
    for k in range(n):
        piv = A[k][k]
        for i in range(k + 1, n):
            if A[i][k] is None:
                continue
            f = A[i][k] / piv
            for j in range(k + 1, n):
                if A[k][j] is not None:
                    A[i][j] = -f * A[k][j] if A[i][j] is None else A[i][j] - f * A[k][j]
            x[i] = x[i] - f * x[k]
    y = [None] * n
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for j in range(k + 1, n):
            if A[k][j] is not None:
                acc = acc - A[k][j] * y[j]
        y[k] = acc / A[k][k]
    return np.stack(y, axis=-1)


def _matvec(M, x):
    return np.einsum('...ij,...j->...i', M, x)


class _Plant:
    """The true arm of a (sub-)batch of runs: closed-form dynamics, friction, disturbance."""

    def __init__(self, arm: ClosedFormArm, visc, coul, amp, freq, phase, zero=None):
        self.arm = arm
        self.n = arm.n
        self.visc, self.coul = visc, coul
        self.amp, self.freq, self.phase = amp, freq, phase
        self.dry = coul > 0.0
        self.dryf = self.dry.astype(float)
        self.any_dry = bool(self.dry.any())
        self.eye = np.eye(arm.n)
        if zero is None:
            # entries of D that the closed form leaves at 0 whatever q is (checked at 8 q's)
            probe = np.random.default_rng(0).uniform(-3.0, 3.0, (8, arm.n))
            zero = np.all(arm.inertia(probe) == 0.0, axis=0)
        self.zero = zero
        self._dist_t = None
        self._dist_v = None

    def take(self, idx) -> '_Plant':
        return _Plant(self.arm, self.visc[idx], self.coul[idx], self.amp[idx], self.freq[idx],
                      self.phase[idx], self.zero)

    def dist(self, t):
        """d(t), (B, n); t a float (cached: RK4 asks twice for t + h/2) or (B, 1) times."""
        if isinstance(t, float):
            if t != self._dist_t:
                self._dist_v = self.amp * np.cos(self.freq * t + self.phase)
                self._dist_t = t
            return self._dist_v
        return self.amp * np.cos(self.freq * t + self.phase)

    def accel(self, t, q, v, ub, held):
        """(q'', lambda) with the dry signs frozen in ``ub = u - s Fd`` and the joints of mask
        `held` at rest (q''_held = 0; lambda = the force that holds them, 0 elsewhere)."""
        arm = self.arm
        b = ub - self.visc * v - self.dist(t) - arm.nonlinear(q, v)
        D = arm.inertia(q)
        if held is None:
            return _solve_spd(D, b, self.zero), None
        # held rows and columns replaced by the identity: D_FF x_F = b_F, x_S = 0, still SPD
        mask = held[..., :, None] | held[..., None, :]
        ddq = _solve_spd(np.where(mask, self.eye, D), np.where(held, 0.0, b), self.zero)
        return ddq, np.where(held, b - _matvec(D, ddq), 0.0)


class _Mode:
    """Frozen friction mode of a (sub-)batch: signs s, held mask (None: none held)."""

    __slots__ = ('s', 'held', 'ub')

    def __init__(self, s, held, ub):
        self.s, self.held, self.ub = s, held, ub

    def take(self, idx) -> '_Mode':
        return _Mode(self.s[idx], None if self.held is None else self.held[idx], self.ub[idx])


class _HybridIntegrator:
    """integrate.Integrator's hybrid stick/slip RK4, over a batch (see the module docstring)."""

    def __init__(self, plant: _Plant, time_tol: float = 1e-12, max_events: int = 50):
        self.plant = plant
        self.tol = time_tol
        self.max_events = max_events
        self.events = 0

    # ---------------------------------------------------------------- modes
    def mode(self, plant: _Plant, t, q, v, u) -> _Mode:
        """integrate.Integrator._mode over a batch; t a float or (B, 1) per-run times."""
        s = np.sign(v) * plant.dryf
        zero = plant.dry & (v == 0.0)
        if not zero.any():
            return _Mode(s, None, u - s * plant.coul)
        held = zero.copy()
        rows = np.flatnonzero(zero.any(axis=1))   # only runs with a joint at rest decide
        p = plant.take(rows)
        tr = t[rows] if np.ndim(t) else t
        qr, vr, ur = q[rows], v[rows], u[rows]
        sr, hr = s[rows], held[rows]
        local = np.arange(rows.size)
        for _ in range(plant.n):     # greedy: release the largest excess, re-check the rest
            _, lam = p.accel(tr, qr, vr, ur - sr * p.coul, hr)
            excess = np.where(hr, np.abs(lam) - p.coul, -np.inf)
            k = np.argmax(excess, axis=1)
            release = excess[local, k] > 0.0
            if not release.any():
                break
            r, j = local[release], k[release]
            hr[r, j] = False
            sr[r, j] = np.where(lam[r, j] > 0.0, 1.0, -1.0)
            if not hr.any():
                break
        s[rows], held[rows] = sr, hr
        return _Mode(s, held if held.any() else None, u - s * plant.coul)

    def _piece(self, plant, mode, t, q, v, h):
        """RK4 over one smooth piece of length h (float or (B, 1)) in a frozen mode."""
        if mode.held is not None and mode.held.all():
            return q, v           # everything held: the state does not move
        return _rk4(lambda tt, qq, vv: plant.accel(tt, qq, vv, mode.ub, mode.held)[0],
                    t, q, v, h)

    def _triggers(self, plant, mode, t, q1, v1):
        """(cross, brk) masks at the end of a piece: crossings of s v = 0, breakaways."""
        cross = mode.s * v1 < 0.0
        if mode.held is None:
            return cross, None
        _, lam = plant.accel(t, q1, v1, mode.ub, mode.held)
        brk = mode.held & (np.abs(lam) > plant.coul)
        return cross, brk

    # ---------------------------------------------------------------- a sample period
    def step(self, q, v, u, t, T, nsub):
        """(q, v) at t + T from t with u held (integrate.Integrator._advance, batched)."""
        plant = self.plant
        h = T / nsub
        if not plant.any_dry:
            mode = _Mode(np.zeros_like(v), None, u)
            for k in range(nsub):
                q, v = self._piece(plant, mode, t + k * h, q, v, h)
            return q, v
        for k in range(nsub):
            tc = t + k * h
            t_end = t + (k + 1) * h
            mode = self.mode(plant, tc, q, v, u)
            hh = t_end - tc
            q1, v1 = self._piece(plant, mode, tc, q, v, hh)
            cross, brk = self._triggers(plant, mode, tc + hh, q1, v1)
            hit = cross.any(axis=1) if brk is None else (cross | brk).any(axis=1)
            if hit.any():
                idx = np.flatnonzero(hit)
                held = np.zeros_like(cross) if mode.held is None else mode.held
                qe, ve = self._events(plant.take(idx), u[idx], tc, t_end,
                                      _Mode(mode.s[idx], held[idx], mode.ub[idx]),
                                      q[idx], v[idx], q1[idx], v1[idx], cross[idx],
                                      np.zeros_like(cross[idx]) if brk is None else brk[idx])
                q1, v1 = q1.copy(), v1.copy()
                q1[idx], v1[idx] = qe, ve
            q, v = q1, v1
        return q, v

    def _events(self, plant, u, tc0, t_end, mode, q, v, q1, v1, cross, brk):
        """Runs with an event in the piece [tc, t_end] that ends at (q1, v1): locate it,
        switch there, integrate on in the new mode, until every run reaches t_end.

        Arrays are per run of this sub-batch; `mode.held` and `brk` are full bool arrays.
        """
        B = len(q)
        tc = np.full(B, float(tc0))
        nev = np.zeros(B, dtype=int)
        out_q, out_v = np.empty_like(q), np.empty_like(v)
        live = np.arange(B)
        while live.size:
            p = plant.take(live)
            m = _Mode(mode.s[live], mode.held[live] if mode.held[live].any() else None,
                      mode.ub[live])
            hh = t_end - tc[live]
            theta, qt, vt = self._locate(p, m, tc[live][:, None], q[live], v[live],
                                         hh[:, None], cross[live],
                                         brk[live] if brk[live].any() else None,
                                         q1[live], v1[live])
            self.events += len(live)
            tnew = np.where(theta >= 1.0, t_end, tc[live] + theta * hh)
            crossed = cross[live] & (m.s * vt <= 0.0)
            vt = np.where(crossed, 0.0, vt)
            nev[live] += 1
            m2 = self.mode(p, tnew[:, None], qt, vt, u[live])
            rest = t_end - tnew
            go = rest > 0.0
            out_q[live[~go]], out_v[live[~go]] = qt[~go], vt[~go]
            if not go.any():
                break
            g = np.flatnonzero(go)
            live, qt, vt, tnew, m2 = live[g], qt[g], vt[g], tnew[g], m2.take(g)
            p = plant.take(live)
            hh2 = rest[g]
            qa, va = self._piece(p, m2, tnew[:, None], qt, vt, hh2[:, None])
            c2, b2 = self._triggers(p, m2, (tnew + hh2)[:, None], qa, va)
            b2 = np.zeros_like(c2) if b2 is None else b2
            again = (c2 | b2).any(axis=1) & (nev[live] < self.max_events)
            out_q[live[~again]], out_v[live[~again]] = qa[~again], va[~again]
            a = np.flatnonzero(again)
            live = live[a]
            if not live.size:
                break
            tc[live] = tnew[a]
            q[live], v[live] = qt[a], vt[a]
            q1[live], v1[live] = qa[a], va[a]
            cross[live], brk[live] = c2[a], b2[a]
            mode.s[live], mode.ub[live] = m2.s[a], m2.ub[a]
            mode.held[live] = False if m2.held is None else m2.held[a]
        return out_q, out_v

    def _locate(self, plant, mode, t0, q0, v0, h, cross, brk, q1, v1):
        """integrate._locate over a batch: earliest theta in (0, 1] where an event function
        (s_j v_j of `cross`, level_j - |lambda_j| of `brk`) changes sign; state there."""
        level = plant.coul

        def g(theta, qq, vv, rows):
            val = np.where(cross[rows], mode.s[rows] * vv, np.inf).min(axis=1)
            if brk is not None and mode.held is not None:
                held = mode.held[rows]
                _, lam = plant.take(rows).accel(t0[rows] + theta[:, None] * h[rows], qq, vv,
                                                mode.ub[rows], held)
                val = np.minimum(val, np.where(brk[rows], level[rows] - np.abs(lam),
                                               np.inf).min(axis=1))
            return val

        def stepper(theta, rows):
            m = mode.take(rows)
            return self._piece(plant.take(rows), m, t0[rows], q0[rows], v0[rows],
                               theta[:, None] * h[rows])

        B = len(q0)
        allr = np.arange(B)
        a = np.zeros(B)
        b = np.ones(B)
        ga = g(a, q0, v0, allr)
        gb = g(b, q1, v1, allr)
        qb, vb = q1.copy(), v1.copy()
        final = gb >= 0.0                     # nothing crossed after all
        # an event function starting at zero: find a point where all are positive first
        start = (~final) & (ga <= 0.0)
        if start.any():
            rows = np.flatnonzero(start)
            c = np.full(rows.size, 0.5)
            searching = np.ones(rows.size, bool)
            for _ in range(40):
                if not searching.any():
                    break
                r = rows[searching]
                cs = c[searching]
                qc, vc = stepper(cs, r)
                gc = g(cs, qc, vc, r)
                pos = gc > 0.0
                rp, rn = r[pos], r[~pos]
                a[rp], ga[rp] = cs[pos], gc[pos]
                b[rn], gb[rn] = cs[~pos], gc[~pos]
                qb[rn], vb[rn] = qc[~pos], vc[~pos]
                s_idx = np.flatnonzero(searching)
                searching[s_idx[pos]] = False
                c[s_idx[~pos]] *= 0.5
            final[rows[searching]] = True      # never positive: the event at the start
        side = np.zeros(B, dtype=int)
        active = ~final
        hv = h[:, 0]
        for _ in range(100):
            active &= (b - a) * hv > self.tol
            if not active.any():
                break
            r = np.flatnonzero(active)
            ar, br, gar, gbr = a[r], b[r], ga[r], gb[r]
            c = br - gbr * (br - ar) / (gbr - gar)
            lo, hi = ar + 0.01 * (br - ar), br - 0.01 * (br - ar)
            out = ~((lo < c) & (c < hi))
            wide = out & ((br - ar) * hv[r] > 1e3 * self.tol)
            c = np.where(wide, np.minimum(np.maximum(c, lo), hi), c)
            c = np.where(out & ~((ar < c) & (c < br)), 0.5 * (ar + br), c)
            qc, vc = stepper(c, r)
            gc = g(c, qc, vc, r)
            neg = gc <= 0.0
            rn, rp = r[neg], r[~neg]
            b[rn], gb[rn] = c[neg], gc[neg]
            qb[rn], vb[rn] = qc[neg], vc[neg]
            ga[rn] = np.where(side[rn] == -1, 0.5 * ga[rn], ga[rn])
            side[rn] = -1
            a[rp], ga[rp] = c[~neg], gc[~neg]
            gb[rp] = np.where(side[rp] == 1, 0.5 * gb[rp], gb[rp])
            side[rp] = 1
            active[r[gc == 0.0]] = False
        return b, qb, vb


# ============================================================== the batched law

class _BatchDsmc:
    """DsmcLaw.step over a batch: the law's gains and reference, per-run model errors."""

    def __init__(self, law: DsmcLaw, arm: ClosedFormArm, scale, nvisc, ncoul):
        self.law = law
        self.arm = arm
        self.T = law.T
        self.lam, self.h = law.lam, law.h
        self.lam_T = law.lam / law.T
        self.delta_a, self.delta_d_T = law.delta_a, law.delta_d.T
        self.p = law.p
        self.terminal = law.terminal
        self.boundary = law.boundary
        self.any_boundary = bool(np.any(law.boundary))
        lim = law.saturate.limits
        self.limits = lim if law.saturate.active else None
        self.a, self.b, self.c, self.f = (scale[:, i:i + 1] for i in range(4))
        self.nvisc, self.ncoul = nvisc, ncoul
        self.reference = law.reference
        self.dq_d_prev = None

    def start(self):
        _, dq_d_prev, _ = self.reference(-self.T)
        self.dq_d_prev = np.asarray(dq_d_prev, dtype=float)

    def step(self, tau, q, dq):
        T, lam, h = self.T, self.lam, self.h
        q_d, dq_d, _ = self.reference(tau)
        e_p, e_v = q - q_d, dq - dq_d
        ff = (dq_d - self.dq_d_prev) / T
        if self.terminal:
            p_ep = np.sign(e_p) * np.abs(e_p) ** self.p
            x = e_p + T * e_v
            ahead = self.lam_T * (np.sign(x) * np.abs(x) ** self.p)
            s = e_v + lam * p_ep
            shaping = ahead - self.lam_T * p_ep
            eps = self.delta_a + np.abs(ahead - ff) @ self.delta_d_T + h * np.abs(s)
        else:
            s = e_v + lam * e_p
            shaping = lam * e_v
            eps = self.delta_a + np.abs(shaping - ff) @ self.delta_d_T + h * np.abs(s)
        arm = self.arm
        D = arm.inertia(q)
        G = arm.gravity(q)
        cdq = arm.nonlinear(q, dq) - G
        n_hat = (self.b * cdq + self.c * G
                 + self.f * (self.nvisc * dq + np.sign(dq) * self.ncoul))
        sw = s / (np.abs(s) + self.boundary) if self.any_boundary else np.sign(s)
        u = n_hat + self.a * _matvec(D, ff - shaping - h * s - eps * sw)
        if self.limits is not None:
            u = np.minimum(np.maximum(u, -self.limits), self.limits)
        self.dq_d_prev = dq_d
        return u, s, eps, q_d, dq_d


# ============================================================== the loop

def simulate_batch(arm, law: DsmcLaw, *, sample_time: float, duration: float, q0, dq0=None,
                   scale=None, nominal_viscous=None, nominal_coulomb=None, viscous=None,
                   coulomb=None, amplitude=None, frequency=None, phase=None,
                   substeps: int = 1, effort_limits=None, record=('q', 'dq', 'u', 's'),
                   summary_from: float = 3.0, runs: int | None = None,
                   time_tol: float = 1e-12) -> BatchResult:
    """Run B closed loops of `law` against the closed-form `arm` together.

    Parameters
    ----------
    arm : str or ClosedFormArm
        'scara_3dof' or 'planar_2dof' (the plant; its friction is `viscous`, `coulomb`).
    law : DsmcLaw
        The law every run uses (gains, reference, T, effort limits); its model supplies the
        default model errors (``model.scale``) and nominal friction.
    sample_time, duration : float
        T and the run length [s]; N = round(duration / T) + 1 samples, as `sim.simulate`.
    q0, dq0 : array_like, (n,) or (B, n)
    scale : array_like, (4,) or (B, 4)
        Controller factors (inertia, coriolis, gravity, friction) per run.
    nominal_viscous, nominal_coulomb : (n,) or (B, n)
        The controller's friction before its factor (default: the law model's).
    viscous, coulomb : (n,) or (B, n)
        The plant's friction of eq. 49 (default: the law model's arm friction).
    amplitude, frequency, phase : (n,) or (B, n)
        d_i(t) = A_i cos(w_i t + phi_i) (default: none).
    substeps : int
        RK4 sub-steps per period.
    effort_limits : (n,)
        The plant clips the held torque (as arm_sim does).
    record : tuple of str
        Per-step fields to keep, from `RECORDABLE` (memory: N B n 8 bytes each).
    summary_from : float
        Start [s] of the window of the rms-error and max|s| summaries.
    runs : int, optional
        B, when no per-run input has a batch axis.
    """
    if not isinstance(law, DsmcLaw):
        raise ValueError(f'the batch simulator runs DLSMC / DTSMC laws, got {type(law).__name__}')
    arm = closed_form_arm(arm) if isinstance(arm, str) else arm
    n = arm.n
    if law.n != n:
        raise ValueError(f'law has {law.n} joints, arm {arm.name} has {n}')
    bad = set(record) - set(RECORDABLE)
    if bad:
        raise ValueError(f'cannot record {sorted(bad)}; recordable: {RECORDABLE}')
    model = law.model
    base = getattr(model, 'base', model)
    fr = base.friction
    if fr.static is not None:
        raise ValueError('the batch simulator has no static (Stribeck) friction')
    ms = getattr(model, 'scale', None)
    default_scale = [1.0] * 4 if ms is None else [ms.inertia, ms.coriolis, ms.gravity,
                                                   ms.friction]
    B = runs if runs is not None else _runs_of(q0, dq0, scale, nominal_viscous,
                                                 nominal_coulomb, viscous, coulomb, amplitude,
                                                 frequency, phase)
    zeros = np.zeros(n)
    q = _per_run(q0, B, n, 'q0').copy()
    dq = _per_run(zeros if dq0 is None else dq0, B, n, 'dq0').copy()
    sc = np.asarray(default_scale if scale is None else scale, dtype=float)
    sc = np.ascontiguousarray(np.broadcast_to(sc, (B, 4)))
    if np.any(sc < 0.0) or not np.all(np.isfinite(sc)):
        raise ValueError('scale factors must be finite and >= 0')
    pv = lambda x, d, w: _per_run(d if x is None else x, B, n, w)
    plant = _Plant(arm, pv(viscous, fr.viscous, 'viscous'), pv(coulomb, fr.coulomb, 'coulomb'),
                   pv(amplitude, zeros, 'amplitude'), pv(frequency, zeros, 'frequency'),
                   pv(phase, zeros, 'phase'))
    if np.any(plant.visc < 0.0) or np.any(plant.coul < 0.0):
        raise ValueError('friction must be >= 0')
    ctl = _BatchDsmc(law, arm, sc, pv(nominal_viscous, fr.viscous, 'nominal_viscous'),
                     pv(nominal_coulomb, fr.coulomb, 'nominal_coulomb'))
    integ = _HybridIntegrator(plant, time_tol=time_tol)
    T = float(sample_time)
    if not (T > 0.0 and math.isfinite(T)):
        raise ValueError(f'sample_time must be > 0, got {sample_time}')
    nsub = int(substeps)
    if nsub < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps}')
    lim = None if effort_limits is None or not np.any(np.isfinite(effort_limits)) else \
        np.asarray(effort_limits, dtype=float)
    N = int(round(duration / T)) + 1
    fields = {k: np.empty((N, B, n)) for k in record}
    q_d_all, dq_d_all = np.empty((N, n)), np.empty((N, n))
    sum_e2 = np.zeros((B, n))
    count = 0
    max_s = np.zeros((B, n))
    max_u = np.zeros((B, n))
    ctl.start()
    e = np.zeros((B, n))
    for k in range(N):
        t = k * T
        u, s, gain, q_d, dq_d = ctl.step(t, q, dq)
        if lim is not None:
            u = np.minimum(np.maximum(u, -lim), lim)
        q_d_all[k], dq_d_all[k] = q_d, dq_d
        for name, arr in fields.items():
            arr[k] = {'q': q, 'dq': dq, 'u': u, 's': s, 'gain': gain}[name]
        e = q - q_d
        if t >= summary_from - 1e-12:
            sum_e2 += e * e
            count += 1
            np.maximum(max_s, np.abs(s), out=max_s)
        np.maximum(max_u, np.abs(u), out=max_u)
        if k + 1 < N:
            q, dq = integ.step(q, dq, u, t, T, nsub)
    rms = np.sqrt(sum_e2 / count) if count else np.full((B, n), np.nan)
    return BatchResult(t=np.arange(N) * T, fields=fields, q_d=q_d_all, dq_d=dq_d_all,
                       rms_error=rms, max_abs_s=max_s, max_abs_u=max_u,
                       final_error=np.abs(e), summary_from=float(summary_from),
                       events=integ.events)


def batch_from_scenario(scenario, runs: int | None = None, *, duration: float | None = None,
                        substeps: int | None = None, **per_run) -> BatchResult:
    """`simulate_batch` with a scenario's settings (as `Scenario.simulate`), per-run inputs
    (keywords of `simulate_batch`, e.g. from `monte_carlo_inputs`) overriding them."""
    from .params import build_law, build_plant
    setup = build_plant(scenario.plant)
    law = build_law(scenario.controller, q_start=setup.q0)
    name = setup.model.name
    dist = setup.disturbance
    fr = setup.model.friction
    kw = dict(q0=setup.q0, dq0=setup.dq0, viscous=fr.viscous, coulomb=fr.coulomb,
              amplitude=dist.amplitude, frequency=dist.frequency, phase=dist.phase,
              effort_limits=setup.effort_limits)
    kw.update(per_run)
    dur = float(scenario.plant.get('duration') or 10.0) if duration is None else duration
    sub = int(scenario.plant.get('substeps', 4)) if substeps is None else substeps
    return simulate_batch(name, law, sample_time=setup.sample_time, duration=dur,
                          substeps=sub, runs=runs, **kw)
