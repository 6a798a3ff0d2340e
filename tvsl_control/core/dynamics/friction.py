"""Joint friction of paper 001, eq. 2 (eq. 49 without the Stribeck term): what the plant feels
and the controller's F^ estimates. The integrator's stick/slip handling of it is
core/sim/integrate.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ModelError

__all__ = ['Friction']


def _vector(x, n, what, nonneg=True):
    a = np.array(x, dtype=float).reshape(-1)
    if a.size == 1 and n != 1:
        a = np.full(n, a[0])
    if a.shape != (n,):
        raise ModelError(f'{what} must have {n} entries (one per joint), got {a.size}')
    if not np.all(np.isfinite(a)):
        raise ModelError(f'{what} must be finite, got {a}')
    if nonneg and np.any(a < 0):
        raise ModelError(f'{what} must be >= 0, got {a}')
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Friction:
    """Joint friction of paper 001, eq. 2 (and eq. 49 when ``static`` is None).

    ``F_i(q') = Fv_i q'_i + sgn(q'_i) [Fd_i + (Fs_i - Fd_i) exp(-|q'_i| / eps)]``,
    with ``sgn(0) = 0``. Without ``static`` the bracket is just ``Fd_i`` (eq. 49).

    At rest (``q'_i = 0``) the force is not given by this formula but by stiction: the
    integrator (:mod:`tvsl_control.core.sim.integrate`) holds the joint while the force needed is
    within ``breakaway`` (``Fs`` if given, else ``Fd``).

    Parameters
    ----------
    viscous : array_like, shape (n,)
        Fv [N m s/rad] (prismatic: N s/m). A scalar (in any of the three) is broadcast to the
        length of the others.
    coulomb : array_like, shape (n,)
        Fd, dynamic (Coulomb) friction [N m] (prismatic: N).
    static : array_like, shape (n,), optional
        Fs, static friction [N m]; None: no Stribeck term.
    stribeck_velocity : float
        eps of eq. 2 [rad/s], > 0.
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    static: np.ndarray | None = None
    stribeck_velocity: float = 0.01

    def __post_init__(self):
        sizes = [np.size(x) for x in (self.viscous, self.coulomb, self.static) if x is not None]
        n = max(sizes)
        object.__setattr__(self, 'viscous', _vector(self.viscous, n, 'viscous friction'))
        object.__setattr__(self, 'coulomb', _vector(self.coulomb, n, 'Coulomb friction'))
        if self.static is not None:
            object.__setattr__(self, 'static', _vector(self.static, n, 'static friction'))
        eps = float(self.stribeck_velocity)
        if not (eps > 0 and math.isfinite(eps)):
            raise ModelError('stribeck_velocity must be > 0 and finite, '
                             f'got {self.stribeck_velocity}')
        object.__setattr__(self, 'stribeck_velocity', eps)

    def __eq__(self, other):
        if not isinstance(other, Friction):
            return NotImplemented
        same_static = (self.static is None and other.static is None) or (
            self.static is not None and other.static is not None
            and np.array_equal(self.static, other.static))
        return (np.array_equal(self.viscous, other.viscous)
                and np.array_equal(self.coulomb, other.coulomb) and same_static
                and self.stribeck_velocity == other.stribeck_velocity)

    def __hash__(self):
        return hash((self.viscous.tobytes(), self.coulomb.tobytes(),
                     None if self.static is None else self.static.tobytes(),
                     self.stribeck_velocity))

    @property
    def n(self) -> int:
        return self.viscous.size

    @property
    def breakaway(self) -> np.ndarray:
        """The stiction level [N m]: Fs if given, else Fd."""
        return self.coulomb if self.static is None else self.static

    @property
    def has_dry(self) -> bool:
        """True when some joint has a discontinuous (Coulomb or static) term."""
        return bool(np.any(self.breakaway > 0) or np.any(self.coulomb > 0))

    def torque(self, dq) -> np.ndarray:
        """F(dq) of eq. 2 (eq. 49 without ``static``) [N m], shape of ``dq`` (..., n)."""
        dq = np.asarray(dq, dtype=float)
        s = np.sign(dq)
        if self.static is None:
            return self.viscous * dq + s * self.coulomb
        return self.viscous * dq + s * (self.coulomb + (self.static - self.coulomb)
                                        * np.exp(-np.abs(dq) / self.stribeck_velocity))

    @classmethod
    def none(cls, n: int) -> 'Friction':
        """No friction on ``n`` joints."""
        return cls(np.zeros(n), np.zeros(n))
