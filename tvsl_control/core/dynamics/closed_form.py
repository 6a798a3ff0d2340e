"""Closed-form dynamics of the two papers' arms, vectorised over a leading batch axis.

These are the test oracle for the Pinocchio models built from ``tvsl_control/urdf``, a
benchmark baseline and a batch-simulation backend. Plain numpy; every function takes
``q`` (and ``dq``) of shape ``(..., n)`` and returns ``(..., n, n)`` matrices or ``(..., n)``
vectors. The arms' physical parameters are keyword arguments with the papers' defaults;
every function of an arm accepts all of that arm's parameters (and ignores those it does not
need), so ``f(q, **params)`` works for any of them.

The model is written ``D(q) q'' + C(q, q') q' + G(q) = tau`` (friction and disturbance are
outside this module, see :class:`tvsl_control.core.dynamics.friction.Friction`). ``C`` is the
Christoffel-symbol matrix ``C_kj = sum_i c_ijk q'_i``, ``c_ijk = (dD_kj/dq_i + dD_ki/dq_j
- dD_ij/dq_k) / 2``, for which ``D' - 2C`` is skew-symmetric.

planar_2dof (paper 000, eq. 24)
    Two revolute joints, angles from the horizontal, gravity in the plane of motion, point
    masses m1, m2 at the link ends::

        D11 = (m1 + m2) l1^2 + m2 l2^2 + 2 m2 l1 l2 cos q2
        D12 = D21 = m2 l2^2 + m2 l1 l2 cos q2,     D22 = m2 l2^2
        h = m2 l1 l2 sin q2
        C = [[-h q2', -h (q1' + q2')], [h q1', 0]]
        G1 = g [(m1 + m2) l1 cos q1 + m2 l2 cos(q1 + q2)],  G2 = g m2 l2 cos(q1 + q2)
        V  = g [(m1 + m2) l1 sin q1 + m2 l2 sin(q1 + q2)]

    ``C q'`` is eq. 24's ``[-h (q2'^2 + 2 q1' q2'), h q1'^2]``.
    Defaults l1 = 0.4 m, l2 = 0.3 m, m1 = m2 = 1 kg, g = 9.81 m/s^2.

scara_3dof (paper 001, eq. 48, CONSISTENT form)
    Two revolute joints about parallel vertical axes, uniform rods (mass m, length l) for
    links 1 and 2, link 3 a prismatic point mass m3 whose positive direction is down::

        a = l1^2 (m1/3 + m2 + m3) + l2^2 (m2/3 + m3),  b = l1 l2 (m2/2 + m3)
        D11 = a + 2 b cos q2,  D12 = D21 = +b cos q2 + l2^2 (m2/3 + m3)
        D22 = l2^2 (m2/3 + m3),  D33 = m3,  D13 = D23 = 0
        h = b sin q2
        C = [[-h q2', -h (q1' + q2'), 0], [h q1', 0, 0], [0, 0, 0]]
        G = [0, 0, -m3 g],  V = -m3 g q3

    Paper 001 prints D12 = -(b cos q2 + l2^2 (m2/3 + m3)); with that sign the model has no
    Christoffel C matching the printed one and ``D' - 2C`` is not skew-symmetric. The form
    above is the standard SCARA (and the printed D11, D22, D33 = "m33" = m3, G3). Its
    Christoffel C gives the printed first row product ``C11 q1' + C12 q2' = -(m2 + 2 m3)
    l1 l2 sin q2 q1' q2' - (m2/2 + m3) l1 l2 sin q2 q2'^2`` and ``C21 = +q1' (m2/2 + m3) l1 l2
    sin q2`` (printed with a minus). Defaults m1 = 1.0, m2 = 0.8, m3 = 0.5 kg,
    l1 = 1.0, l2 = 0.8 m, g = 9.8 m/s^2.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    'PLANAR_2DOF_DEFAULTS', 'SCARA_3DOF_DEFAULTS',
    'planar_inertia', 'planar_coriolis', 'planar_gravity', 'planar_potential_energy',
    'planar_nonlinear', 'scara_inertia', 'scara_coriolis', 'scara_gravity',
    'scara_potential_energy', 'scara_nonlinear',
    'ClosedFormArm', 'closed_form_arm',
]

PLANAR_2DOF_DEFAULTS = dict(l1=0.4, l2=0.3, m1=1.0, m2=1.0, g=9.81)
SCARA_3DOF_DEFAULTS = dict(l1=1.0, l2=0.8, m1=1.0, m2=0.8, m3=0.5, g=9.8)


def _arr(x, n, what):
    a = np.asarray(x, dtype=float)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ValueError(f'{what} must have shape (..., {n}), got {a.shape}')
    return a


def _coupled_coriolis(h, dq, n):
    """Christoffel C of the two-link coupling h = b sin q2, padded to n x n."""
    dq1 = dq[..., 0]
    dq2 = dq[..., 1]
    out = np.zeros(dq.shape[:-1] + (n, n))
    out[..., 0, 0] = -h * dq2
    out[..., 0, 1] = -h * (dq1 + dq2)
    out[..., 1, 0] = h * dq1
    return out


def _coupled_bias(h, dq):
    """C(q, dq) dq of the two-link coupling h = b sin q2, shape of dq (the product written
    out: einsum over the padded C costs 3x as much on a batch)."""
    dq1 = dq[..., 0]
    dq2 = dq[..., 1]
    out = np.zeros(dq.shape)
    out[..., 0] = -h * dq2 * dq1 - h * (dq1 + dq2) * dq2
    out[..., 1] = h * dq1 * dq1
    return out


# --------------------------------------------------------------------------- planar_2dof

def planar_inertia(q, *, l1=0.4, l2=0.3, m1=1.0, m2=1.0, g=9.81):
    """Inertia matrix D(q) of the planar 2-DOF arm [kg m^2], shape (..., 2, 2).

    Parameters
    ----------
    q : array_like, shape (..., 2)
        Joint angles [rad], from the horizontal.
    l1, l2 : float
        Link lengths [m].
    m1, m2 : float
        Point masses at the link ends [kg].
    g : float
        Unused here (accepted so that one parameter dict fits every function).
    """
    q = _arr(q, 2, 'q')
    c2 = np.cos(q[..., 1])
    b = m2 * l1 * l2
    d22 = m2 * l2 * l2
    out = np.empty(q.shape[:-1] + (2, 2))
    out[..., 0, 0] = (m1 + m2) * l1 * l1 + d22 + 2.0 * b * c2
    out[..., 0, 1] = out[..., 1, 0] = d22 + b * c2
    out[..., 1, 1] = d22
    return out


def planar_coriolis(q, dq, *, l1=0.4, l2=0.3, m1=1.0, m2=1.0, g=9.81):
    """Christoffel Coriolis matrix C(q, dq) of the planar arm [kg m^2 / s], shape (..., 2, 2).

    ``C @ dq`` is the Coriolis/centripetal torque [N m] of eq. 24.
    """
    q = _arr(q, 2, 'q')
    dq = _arr(dq, 2, 'dq')
    h = m2 * l1 * l2 * np.sin(q[..., 1])
    return _coupled_coriolis(h, dq, 2)


def planar_gravity(q, *, l1=0.4, l2=0.3, m1=1.0, m2=1.0, g=9.81):
    """Gravity torque G(q) of the planar arm [N m], shape (..., 2)."""
    q = _arr(q, 2, 'q')
    c12 = np.cos(q[..., 0] + q[..., 1])
    out = np.empty(q.shape)
    out[..., 1] = g * m2 * l2 * c12
    out[..., 0] = g * (m1 + m2) * l1 * np.cos(q[..., 0]) + out[..., 1]
    return out


def planar_nonlinear(q, dq, *, l1=0.4, l2=0.3, m1=1.0, m2=1.0, g=9.81):
    """C(q, dq) dq + G(q) of the planar arm [N m], shape (..., 2)."""
    q = _arr(q, 2, 'q')
    dq = _arr(dq, 2, 'dq')
    h = m2 * l1 * l2 * np.sin(q[..., 1])
    return _coupled_bias(h, dq) + planar_gravity(q, l1=l1, l2=l2, m1=m1, m2=m2, g=g)


def planar_potential_energy(q, *, l1=0.4, l2=0.3, m1=1.0, m2=1.0, g=9.81):
    """Potential energy V(q) of the planar arm [J], zero with the arm horizontal, shape (...)."""
    q = _arr(q, 2, 'q')
    return g * ((m1 + m2) * l1 * np.sin(q[..., 0]) + m2 * l2 * np.sin(q[..., 0] + q[..., 1]))


# --------------------------------------------------------------------------- scara_3dof

def scara_inertia(q, *, l1=1.0, l2=0.8, m1=1.0, m2=0.8, m3=0.5, g=9.8):
    """Inertia matrix D(q) of the SCARA (consistent eq. 48), shape (..., 3, 3).

    Units: kg m^2 in the revolute block, kg for D33.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        [q1 rad, q2 rad, q3 m (positive down)].
    l1, l2 : float
        Rod lengths [m].
    m1, m2, m3 : float
        Rod masses and the prismatic point mass [kg].
    g : float
        Unused here.
    """
    q = _arr(q, 3, 'q')
    c2 = np.cos(q[..., 1])
    b = l1 * l2 * (0.5 * m2 + m3)
    d22 = l2 * l2 * (m2 / 3.0 + m3)
    out = np.zeros(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = l1 * l1 * (m1 / 3.0 + m2 + m3) + d22 + 2.0 * b * c2
    out[..., 0, 1] = out[..., 1, 0] = d22 + b * c2
    out[..., 1, 1] = d22
    out[..., 2, 2] = m3
    return out


def scara_coriolis(q, dq, *, l1=1.0, l2=0.8, m1=1.0, m2=0.8, m3=0.5, g=9.8):
    """Christoffel Coriolis matrix C(q, dq) of the SCARA, shape (..., 3, 3)."""
    q = _arr(q, 3, 'q')
    dq = _arr(dq, 3, 'dq')
    h = l1 * l2 * (0.5 * m2 + m3) * np.sin(q[..., 1])
    return _coupled_coriolis(h, dq, 3)


def scara_gravity(q, *, l1=1.0, l2=0.8, m1=1.0, m2=0.8, m3=0.5, g=9.8):
    """Gravity force G(q) = [0, 0, -m3 g] of the SCARA [N m, N m, N], shape (..., 3)."""
    q = _arr(q, 3, 'q')
    out = np.zeros(q.shape)
    out[..., 2] = -m3 * g
    return out


def scara_nonlinear(q, dq, *, l1=1.0, l2=0.8, m1=1.0, m2=0.8, m3=0.5, g=9.8):
    """C(q, dq) dq + G(q) of the SCARA [N m, N m, N], shape (..., 3)."""
    q = _arr(q, 3, 'q')
    dq = _arr(dq, 3, 'dq')
    out = _coupled_bias(l1 * l2 * (0.5 * m2 + m3) * np.sin(q[..., 1]), dq)
    out[..., 2] -= m3 * g
    return out


def scara_potential_energy(q, *, l1=1.0, l2=0.8, m1=1.0, m2=0.8, m3=0.5, g=9.8):
    """Potential energy V(q) = -m3 g q3 of the SCARA [J], shape (...)."""
    q = _arr(q, 3, 'q')
    return -m3 * g * q[..., 2]


# --------------------------------------------------------------------------- bundle

_FUNCS = {
    'planar_2dof': (2, PLANAR_2DOF_DEFAULTS, planar_inertia, planar_coriolis, planar_gravity,
                    planar_potential_energy, planar_nonlinear),
    'scara_3dof': (3, SCARA_3DOF_DEFAULTS, scara_inertia, scara_coriolis, scara_gravity,
                   scara_potential_energy, scara_nonlinear),
}


@dataclass(frozen=True)
class ClosedFormArm:
    """One arm's closed forms with fixed parameters; every method is vectorised.

    Build with :func:`closed_form_arm`. An
    :class:`~tvsl_control.core.dynamics.interface.ArmDynamics` (``data`` is accepted and
    ignored); no friction (``friction_torque`` is zero), so ``forward_dynamics`` solves
    ``D q'' = tau - C q' - G`` (subtract friction and disturbance from ``tau`` first).
    """

    name: str
    n: int
    params: dict = field(default_factory=dict)

    def create_data(self):
        """None: the closed forms need no scratch space."""
        return None

    def inertia(self, q, data=None):
        return _FUNCS[self.name][2](q, **self.params)

    def coriolis(self, q, dq, data=None):
        return _FUNCS[self.name][3](q, dq, **self.params)

    def gravity(self, q, data=None):
        return _FUNCS[self.name][4](q, **self.params)

    def potential_energy(self, q):
        return _FUNCS[self.name][5](q, **self.params)

    def nonlinear(self, q, dq, data=None):
        """C(q, dq) dq + G(q), shape (..., n) (the product written out, not C @ dq)."""
        return _FUNCS[self.name][6](q, dq, **self.params)

    def friction_torque(self, dq):
        """Zeros of the shape of ``dq``: the closed forms carry no friction (module docstring)."""
        return np.zeros(np.shape(dq))

    def inverse_dynamics(self, q, dq, ddq, data=None):
        """D(q) ddq + C(q, dq) dq + G(q) [N m | N], shape (..., n)."""
        ddq = np.asarray(ddq, dtype=float)
        return np.einsum('...ij,...j->...i', self.inertia(q), ddq) + self.nonlinear(q, dq)

    def kinetic_energy(self, q, dq):
        """dq^T D dq / 2 [J], shape (...)."""
        dq = np.asarray(dq, dtype=float)
        return 0.5 * np.einsum('...i,...ij,...j->...', dq, self.inertia(q), dq)

    def forward_dynamics(self, q, dq, tau):
        """q'' solving D q'' + C q' + G = tau, shape (..., n)."""
        rhs = np.asarray(tau, dtype=float) - self.nonlinear(q, dq)
        return np.linalg.solve(self.inertia(q), rhs[..., None])[..., 0]


def closed_form_arm(name: str, **params) -> ClosedFormArm:
    """The closed forms of builtin arm ``name`` ('planar_2dof' or 'scara_3dof').

    ``params`` override the paper's defaults (l1, l2, m1, m2[, m3], g); unknown keys raise
    ``ValueError``.
    """
    if name not in _FUNCS:
        raise ValueError(f'no closed form for arm {name!r}; known: {sorted(_FUNCS)}')
    n, defaults = _FUNCS[name][:2]
    unknown = set(params) - set(defaults)
    if unknown:
        raise ValueError(f'unknown parameters for {name}: {sorted(unknown)}; '
                         f'known: {sorted(defaults)}')
    return ClosedFormArm(name, n, {**defaults, **{k: float(v) for k, v in params.items()}})
