"""The plant of the batch simulator (core/sim/batch.py): B arms stepped together over a leading
batch axis ``(B, n)``.

`BatchPlant` is the true arm of each run (closed-form D, C, G of
:mod:`tvsl_control.core.dynamics.closed_form`, eq. 49 friction, ``d_i = A_i cos(w_i t + phi_i)``) with
q'' from an unpivoted symmetric elimination (`solve_spd`: D is SPD). `HybridIntegrator` is
:class:`tvsl_control.core.sim.integrate.Integrator`'s hybrid stick/slip RK4 written over the batch:
the dry-friction signs frozen over a sub-step, a sliding joint whose ``s_i q'_i`` turns negative
has its crossing located (Illinois regula falsi on the RK4 step length, to ``time_tol``) and is
set to rest there, a joint at rest held while the force that holds it stays within the Coulomb
level and released (largest excess first) above it, its breakaway located the same way. The
runs with an event in a sub-step are handled as a sub-batch, so the rest pay nothing.
"""
from __future__ import annotations

import numpy as np

from ..dynamics.closed_form import ClosedFormArm
from .rk4 import rk4  # the single run's RK4 (h a float or (B, 1)): one order of operations

__all__ = ['solve_spd', 'matvec', 'BatchPlant', 'BatchMode', 'HybridIntegrator']


def solve_spd(M, b, zero=None):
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


def matvec(M, x):
    return np.einsum('...ij,...j->...i', M, x)


class BatchPlant:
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

    def take(self, idx) -> 'BatchPlant':
        return BatchPlant(self.arm, self.visc[idx], self.coul[idx], self.amp[idx], self.freq[idx],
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
            return solve_spd(D, b, self.zero), None
        # held rows and columns replaced by the identity: D_FF x_F = b_F, x_S = 0, still SPD
        mask = held[..., :, None] | held[..., None, :]
        ddq = solve_spd(np.where(mask, self.eye, D), np.where(held, 0.0, b), self.zero)
        return ddq, np.where(held, b - matvec(D, ddq), 0.0)


class BatchMode:
    """Frozen friction mode of a (sub-)batch: signs s, held mask (None: none held)."""

    __slots__ = ('s', 'held', 'ub')

    def __init__(self, s, held, ub):
        self.s, self.held, self.ub = s, held, ub

    def take(self, idx) -> 'BatchMode':
        return BatchMode(self.s[idx], None if self.held is None else self.held[idx], self.ub[idx])


class HybridIntegrator:
    """integrate.Integrator's hybrid stick/slip RK4, over a batch (see the module docstring)."""

    def __init__(self, plant: BatchPlant, time_tol: float = 1e-12, max_events: int = 50):
        self.plant = plant
        self.tol = time_tol
        self.max_events = max_events
        self.events = 0

    # ---------------------------------------------------------------- modes
    def mode(self, plant: BatchPlant, t, q, v, u) -> BatchMode:
        """integrate.Integrator._mode over a batch; t a float or (B, 1) per-run times."""
        s = np.sign(v) * plant.dryf
        zero = plant.dry & (v == 0.0)
        if not zero.any():
            return BatchMode(s, None, u - s * plant.coul)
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
        return BatchMode(s, held if held.any() else None, u - s * plant.coul)

    def _piece(self, plant, mode, t, q, v, h):
        """RK4 over one smooth piece of length h (float or (B, 1)) in a frozen mode."""
        if mode.held is not None and mode.held.all():
            return q, v           # everything held: the state does not move
        return rk4(lambda tt, qq, vv: plant.accel(tt, qq, vv, mode.ub, mode.held)[0],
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
    def step(self, q, v, u, t, T, nsub, plant=None):
        """(q, v) at t + T from t with u held (integrate.Integrator._advance, batched);
        `plant`: the sub-batch of the runs given (default: all of them)."""
        plant = self.plant if plant is None else plant
        h = T / nsub
        if not plant.any_dry:
            mode = BatchMode(np.zeros_like(v), None, u)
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
                                      BatchMode(mode.s[idx], held[idx], mode.ub[idx]),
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
            m = BatchMode(mode.s[live], mode.held[live] if mode.held[live].any() else None,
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
        """friction_events.locate_event over a batch: earliest theta in (0, 1] where an event function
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
