"""The friction mode changes of the plant's hybrid step: what they are (`SwitchEvent`), how a
step records them, and where inside a sub-step one happens (`locate_event`, Illinois regula
falsi on the RK4 step length). The step that uses them is integrate.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['SwitchEvent', 'locate_event', 'record_switches']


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


def record_switches(events, t, crossed, was_held, S_new):
    """Append the SwitchEvents of a mode change at time t."""
    held = np.zeros(was_held.shape, bool) if S_new is None else S_new
    for j in crossed:
        events.append(SwitchEvent(float(t), int(j), 'stick' if held[j] else 'reverse'))
    for j in np.flatnonzero(was_held & ~held):
        if j not in crossed:
            events.append(SwitchEvent(float(t), int(j), 'breakaway'))


def locate_event(rk, lam_fn, t0, q0, v0, h, s, cross, brk, tol, q1, v1):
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
