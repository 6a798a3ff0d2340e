"""The plant's position limits as end stops, and what counts as a diverged state.

A URDF's ``<limit lower upper>`` is a physical stop, not the edge of the model's domain: a
gripper finger that starts at its limit (Baxter's ``l_gripper_l_finger_joint`` at 0) and sags
a micrometre under gravity is resting on its stop, not a simulation that diverged (issue 25).
So after each step the plant applies :class:`EndStops`:

* a joint past a limit is put back on it (``q_i`` clamped to ``[lower_i, upper_i]``), and its
  velocity into the limit is set to 0 (away from it is kept): an **inelastic** end stop, no
  bounce, no penetration in the published state;
* the torque the controller holds is still applied over the next step (the stop reacts to it
  as a wall would): a joint pushed into its stop stays there, one pushed away leaves it.

Within a step the joint moves freely (the stop acts at the step's end, as a sampled contact):
a joint driven into its stop travels at most ``|q''| T^2 / 2`` past it before it is put back
(2e-6 rad for 1 rad/s^2 at T = 2 ms), and the others feel that step's motion of it. Continuous
joints and joints without URDF limits (+-inf) have no stop.

A state is **diverged** (:func:`divergence`) when it is not finite, or when a position or
velocity is absurd (beyond :data:`ABSURD`: no arm moves 1e6 rad/s or reaches a million
radians of a continuous joint without the integration having blown up); the plant stops there.
Every message names the joints.
"""
from __future__ import annotations

import numpy as np

__all__ = ['ABSURD', 'EndStops', 'divergence', 'unit']

ABSURD = 1e6
"""|q| [rad | m] or |dq| [rad/s | m/s] beyond which a finite state is taken for divergence."""

_LISTED = 6  # joints named in one message; the rest are counted


def unit(joint_type: str) -> str:
    """'m' for a prismatic joint, else 'rad'."""
    return 'm' if joint_type == 'prismatic' else 'rad'


class EndStops:
    """Inelastic end stops at the position limits of the model's joints (module docstring).

    Parameters
    ----------
    lower, upper : array_like, shape (n,)
        Position limits [rad | m]; -inf / +inf where a joint has none.
    """

    def __init__(self, lower, upper):
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)
        self.any = bool(np.isfinite(self.lower).any() or np.isfinite(self.upper).any())

    def apply(self, q, dq):
        """(q, dq, hit): the state on the stops; ``hit`` the indices of the joints that were
        past a limit (None when none was: then q and dq are the arrays given)."""
        if not self.any:
            return q, dq, None
        below = q < self.lower
        above = q > self.upper
        past = below | above
        if not past.any():
            return q, dq, None
        hit = np.flatnonzero(past)  # a few joints (fingers resting on a stop every step)
        q = q.copy()
        dq = np.array(dq, dtype=float)
        for i in hit.tolist():
            if below[i]:
                q[i] = self.lower[i]
                if dq[i] < 0.0:
                    dq[i] = 0.0
            else:
                q[i] = self.upper[i]
                if dq[i] > 0.0:
                    dq[i] = 0.0
        return q, dq, hit

    def side(self, i: int, q_i: float) -> str:
        """'lower' or 'upper': the stop joint ``i`` at ``q_i`` rests on."""
        return 'lower' if abs(q_i - self.lower[i]) <= abs(q_i - self.upper[i]) else 'upper'


def divergence(names, q, dq, u=None, t=None) -> str | None:
    """None for a sound state, else what is wrong with it, naming the joints.

    Parameters
    ----------
    names : sequence of str
        Joint names, in the order of ``q``.
    q, dq : ndarray, shape (n,)
        Position [rad | m] and velocity [rad/s | m/s].
    u : ndarray, shape (n,), optional
        The torque held over the step [N m | N], shown for the joints named.
    t : float, optional
        The state's time [s], named in the message.
    """
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    if q.dot(q) + dq.dot(dq) <= ABSURD * ABSURD:
        return None  # every step's case: each |x| <= ABSURD then (NaN and inf fail the test)
    nonfinite = ~(np.isfinite(q) & np.isfinite(dq))
    absurd = ~nonfinite & ((np.abs(q) > ABSURD) | (np.abs(dq) > ABSURD))
    if not (nonfinite.any() or absurd.any()):
        return None
    bad = np.flatnonzero(nonfinite if nonfinite.any() else absurd)
    what = 'non-finite state' if nonfinite.any() else f'state beyond {ABSURD:g} (rad, m, /s)'
    parts = []
    for i in bad[:_LISTED]:
        torque = '' if u is None else f', u = {float(np.asarray(u)[i]):.6g}'
        parts.append(f'{names[i]} q = {q[i]:.6g}, dq = {dq[i]:.6g}{torque}')
    more = f'; and {bad.size - _LISTED} more joints' if bad.size > _LISTED else ''
    when = '' if t is None else f' at t = {t:.6f} s'
    return f'{what}{when}: ' + '; '.join(parts) + more
