"""Arm models on Pinocchio: D(q), C(q, dq), G(q), friction and forward dynamics.

The arm is paper 001's eq. 1,

    D(q) q'' + C(q, q') q' + G(q) + F(q') + d(t) = u,

with ``C`` the Christoffel matrix (``D' - 2C`` skew-symmetric, what Pinocchio's
``computeCoriolisMatrix`` returns) and ``F`` the friction of eq. 2 / eq. 49
(:class:`Friction`). Units: SI, revolute joints in rad, rad/s, N m; prismatic joints in m, m/s, N.

:class:`ArmModel` is the true arm (what the simulator integrates), :class:`NominalModel` the
controller's estimate ``D^ = a D, C^ = b C, G^ = c G, F^ = f F`` (:class:`ModelScale`).

Threading: every dynamics method takes an optional Pinocchio ``data`` (scratch space, one per
thread or node, from :meth:`ArmModel.create_data`). With ``data=None`` the model's own internal
scratch Data is used, which is NOT thread-safe. Methods return fresh arrays.

Friction is friction.py, ModelError errors.py, the builtin arms and `load_model` load.py.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .friction import Friction
from .urdf_arm import UrdfArmError, angle_model, singular_joints, unique_frame_names, urdf_cause

__all__ = ['ModelScale', 'ArmModel', 'NominalModel', 'joint_label']


def _sign0(v: float) -> float:
    """np.sign of a float that is neither > 0 nor < 0: +0.0 for +-0.0, NaN for NaN."""
    return 0.0 if v == 0.0 else v

def joint_label(model, i: int) -> str:
    """How a message names joint ``i`` of ``model``: its name (``left_s1``), or ``joint i+1``
    for a model without names (a closed-form arm)."""
    names = getattr(model, 'joint_names', None)
    return str(names[i]) if names is not None and 0 <= i < len(names) else f'joint {i + 1}'


@dataclass(frozen=True)
class ModelScale:
    """Factors of the controller's estimates (paper 001): D^ = inertia D, C^ = coriolis C,
    G^ = gravity G, F^ = friction F. Each must be finite and >= 0 (1 = exact, 0 = ignored)."""

    inertia: float = 1.0
    coriolis: float = 1.0
    gravity: float = 1.0
    friction: float = 1.0

    def __post_init__(self):
        for name in ('inertia', 'coriolis', 'gravity', 'friction'):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ModelError(f'ModelScale.{name} must be finite and >= 0, got {v}')
            object.__setattr__(self, name, v)


_EXACT = ModelScale()

_f = np.asarray  # used as _f(x) with float arrays; lists and int arrays are converted too


def _limits(values, sign):
    a = np.array(values, dtype=float)
    a[~np.isfinite(a) | (np.abs(a) >= 1e300)] = sign * np.inf
    a.setflags(write=False)
    return a


class ArmModel:
    """An immutable arm: a Pinocchio model (revolute, continuous, prismatic joints), gravity, friction.

    Build with :meth:`from_urdf` or :func:`load_model`. The dynamics methods (``inertia``,
    ``coriolis``, ``gravity``, ``nonlinear``, ``forward_dynamics``, energies) take ``q``, ``dq``
    as float arrays of shape (n,) and an optional ``data`` from :meth:`create_data`; with
    ``data=None`` an internal scratch Data is used (not thread-safe).

    Attributes
    ----------
    name : str
    n : int
        Degrees of freedom (nv; positions are angles, so nq = nv here).
    joint_names : tuple of str
    joint_types : tuple of str
        'revolute' or 'prismatic' per joint.
    gravity_acceleration : float
        g [m/s^2], acting along -z of the base frame.
    friction : Friction
    position_lower, position_upper : ndarray, shape (n,)
        Joint limits [rad or m], +-inf where the URDF gives none.
    effort_limits : ndarray, shape (n,)
        |u_i| limits [N m or N], inf where none (URDF effort absent or <= 0).
    velocity_limits : ndarray, shape (n,)
        [rad/s or m/s], inf where none.
    pin_model : pinocchio.Model
        Do not modify it; the ArmModel and its derived models share it.
    urdf_path : str or None
    continuous : ndarray of bool, shape (n,)
        True for a URDF ``continuous`` joint: Pinocchio's unbounded revolute joint, carried here
        as its angle (an unlimited revolute joint, :func:`~tvsl_control.core.dynamics.urdf_arm.angle_model`).
    base : ArmModel
        Itself; with ``scale`` (ModelScale(), all 1) what makes the arm a
        :class:`~tvsl_control.core.dynamics.interface.ControllerModel` (its own exact estimate).
    """

    __slots__ = ('name', 'n', 'joint_names', 'joint_types', 'gravity_acceleration', 'friction',
                 'position_lower', 'position_upper', 'effort_limits', 'velocity_limits',
                 'pin_model', 'urdf_path', 'continuous', '_data', '_needs_sym', '_visc', '_coul', '_stat',
                 '_eps', '_visc_l', '_coul_l', '__weakref__')

    def __init__(self, pin_model, *, name: str, gravity: float, friction: Friction | None = None,
                 urdf_path: str | None = None):
        g = float(gravity)
        if not (math.isfinite(g) and g >= 0):
            raise ModelError(f'gravity must be finite and >= 0, got {gravity}')
        try:  # continuous joints as unlimited revolute angles (core/dynamics/urdf_arm.py)
            pin_model, continuous = angle_model(pin_model)
        except UrdfArmError as exc:
            raise ModelError(f'model {name!r}: {exc}') from None
        n = pin_model.nv
        if n == 0:
            raise ModelError(f'model {name!r} has no moving joints')
        types = []
        for j in range(1, pin_model.njoints):
            jm = pin_model.joints[j]
            short = jm.shortname()
            if jm.nq != 1 or jm.nv != 1:
                raise ModelError(f'joint {pin_model.names[j]!r} of {name!r} is {short} with '
                                 f'nq = {jm.nq}, nv = {jm.nv}; only 1-DOF revolute/prismatic '
                                 'joints are supported')
            if short.startswith('JointModelP'):
                types.append('prismatic')
            elif short.startswith('JointModelR'):
                types.append('revolute')
            else:
                raise ModelError(f'joint {pin_model.names[j]!r} of {name!r} is {short}; only '
                                 'revolute and prismatic joints are supported')
        pin_model = pin_model.copy()
        unique_frame_names(pin_model)
        grav = pin_model.gravity
        grav.linear = np.array([0.0, 0.0, -g])
        pin_model.gravity = grav
        friction = Friction.none(n) if friction is None else friction
        if not isinstance(friction, Friction):
            raise ModelError(f'friction must be a Friction, got {type(friction).__name__}')
        if friction.n != n:
            raise ModelError(f'friction has {friction.n} joints, model {name!r} has {n}')
        s = object.__setattr__
        s(self, 'name', str(name))
        s(self, 'n', n)
        s(self, 'joint_names', tuple(pin_model.names[1:]))
        s(self, 'joint_types', tuple(types))
        s(self, 'gravity_acceleration', g)
        s(self, 'friction', friction)
        s(self, 'position_lower', _limits(pin_model.lowerPositionLimit, -1))
        s(self, 'position_upper', _limits(pin_model.upperPositionLimit, +1))
        eff = np.array(pin_model.effortLimit, dtype=float)
        eff[~(eff > 0)] = np.inf
        s(self, 'effort_limits', _limits(eff, +1))
        vel = np.array(pin_model.velocityLimit, dtype=float)
        vel[~(vel > 0)] = np.inf
        s(self, 'velocity_limits', _limits(vel, +1))
        s(self, 'pin_model', pin_model)
        s(self, 'urdf_path', urdf_path)
        s(self, 'continuous', np.array(continuous, dtype=bool))
        self.continuous.setflags(write=False)
        s(self, '_data', pin_model.createData())
        # Pinocchio's Python crba fills the lower triangle too; check once, symmetrise if not.
        probe = np.linspace(0.3, 1.1, n)
        M = pin.crba(pin_model, self._data, probe)
        s(self, '_needs_sym', not np.array_equal(M, M.T))
        why = singular_joints(np.triu(M) + np.triu(M, 1).T, self.joint_names)
        if why is not None:
            raise ModelError(f'model {name!r}: {why}')
        s(self, '_visc', friction.viscous)
        s(self, '_coul', friction.coulomb)
        s(self, '_stat', None if friction.static is None else friction.static - friction.coulomb)
        s(self, '_eps', friction.stribeck_velocity)
        # as Python floats, for the per-joint loops of the hot paths
        s(self, '_visc_l', friction.viscous.tolist())
        s(self, '_coul_l', friction.coulomb.tolist())

    def __setattr__(self, key, value):
        raise AttributeError(f'ArmModel is immutable (tried to set {key!r}); use with_friction()')

    def __delattr__(self, key):
        raise AttributeError('ArmModel is immutable')

    def __repr__(self):
        return (f'ArmModel({self.name!r}, n={self.n}, joints={self.joint_names}, '
                f'g={self.gravity_acceleration})')

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(cls, path, name: str | None = None, gravity: float = 9.81,
                  friction: Friction | None = None) -> 'ArmModel':
        """Load an arm from a URDF file.

        Parameters
        ----------
        path : str or os.PathLike
            URDF file.
        name : str, optional
            Model name; default: the URDF robot name.
        gravity : float
            g [m/s^2], along -z of the base frame.
        friction : Friction, optional
            Joint friction; default none (URDF ``<dynamics>`` tags are not read).

        Raises
        ------
        ModelError
            Missing or unreadable file, a URDF Pinocchio rejects, unsupported joints.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ModelError(f'URDF file not found: {path!r}')
        try:
            pm = pin.buildModelFromUrdf(path)
        except Exception as exc:  # pinocchio raises ValueError / RuntimeError / std::exception
            raise ModelError(f'cannot build a model from URDF {path!r}: {exc}'
                             f'{urdf_cause(path)}') from exc
        return cls(pm, name=name or pm.name or os.path.splitext(os.path.basename(path))[0],
                   gravity=gravity, friction=friction, urdf_path=path)

    def singular_at(self, q) -> str | None:
        """None, or why D(q) is singular at ``q`` naming the joints (a point mass that lies on
        a joint's axis there: iCub's head on neck_yaw at q = 0); the plant cannot start there."""
        return singular_joints(self.inertia(q, self.create_data()), self.joint_names)

    def with_friction(self, friction: Friction) -> 'ArmModel':
        """The same arm with another friction (shares the Pinocchio model)."""
        return ArmModel(self.pin_model, name=self.name, gravity=self.gravity_acceleration,
                        friction=friction, urdf_path=self.urdf_path)

    def scaled(self, scale: ModelScale) -> 'NominalModel':
        """The controller's estimate of this arm, scaled by ``scale``."""
        return NominalModel(self, scale)

    def create_data(self):
        """A fresh scratch ``pinocchio.Data``, one per user (thread / node)."""
        return self.pin_model.createData()

    @property
    def base(self) -> 'ArmModel':
        """The arm itself (a ControllerModel's ``base``, core/dynamics/interface.py)."""
        return self

    @property
    def scale(self) -> ModelScale:
        """ModelScale() (all factors 1): the arm is its own exact estimate."""
        return _EXACT

    # ------------------------------------------------------------------ dynamics (hot)
    def inertia(self, q, data=None) -> np.ndarray:
        """D(q), shape (n, n), symmetric [kg m^2 / kg] (pin.crba)."""
        M = pin.crba(self.pin_model, self._data if data is None else data, _f(q))
        if self._needs_sym:
            M = np.triu(M) + np.triu(M, 1).T
        return M

    def coriolis(self, q, dq, data=None) -> np.ndarray:
        """Christoffel C(q, dq), shape (n, n) (pin.computeCoriolisMatrix); D' - 2C is skew."""
        return pin.computeCoriolisMatrix(self.pin_model, self._data if data is None else data,
                                         _f(q), _f(dq))

    def gravity(self, q, data=None) -> np.ndarray:
        """G(q), shape (n,) [N m / N] (pin.computeGeneralizedGravity)."""
        return pin.computeGeneralizedGravity(self.pin_model,
                                             self._data if data is None else data, _f(q))

    def nonlinear(self, q, dq, data=None) -> np.ndarray:
        """C(q, dq) dq + G(q), shape (n,) (pin.nonLinearEffects)."""
        return pin.nonLinearEffects(self.pin_model, self._data if data is None else data, _f(q),
                                    _f(dq))

    def friction_torque(self, dq) -> np.ndarray:
        """F(dq) of eq. 2 / 49, sgn(0) = 0, shape (n,)."""
        dq = np.asarray(dq, dtype=float)
        if self._stat is None:
            return self._visc * dq + np.sign(dq) * self._coul
        return self._visc * dq + np.sign(dq) * (
            self._coul + self._stat * np.exp(-np.abs(dq) / self._eps))

    def inertia_and_bias(self, q, dq, data=None):
        """(D(q), C(q, dq) dq + G(q) + F(dq)): ``inertia`` and ``nonlinear + friction_torque``
        in one call, the same arithmetic (the laws' hot path: one Python call instead of three)."""
        pm = self.pin_model
        data = self._data if data is None else data
        q, dq = _f(q), _f(dq)
        M = pin.crba(pm, data, q)
        if self._needs_sym:
            M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(pm, data, q, dq)
        if self._stat is not None:
            return M, h + self.friction_torque(dq)
        # h + visc dq + sgn(dq) coul per joint on Python floats (NominalModel's reason)
        bias = []
        for hi, vi, visc, coul in zip(h.tolist(), dq.tolist(), self._visc_l, self._coul_l):
            bias.append(hi + (visc * vi + (coul if vi > 0.0 else (-coul if vi < 0.0 else
                                                                  _sign0(vi) * coul))))
        return M, np.array(bias)

    def inverse_dynamics(self, q, dq, ddq, data=None) -> np.ndarray:
        """D(q) ddq + C(q, dq) dq + G(q) (pin.rnea, no friction) [N m / N]; q, dq, ddq of
        shape (n,), or (N, n) for N rows (one RNEA each), the result of the same shape."""
        pm, data = self.pin_model, self._data if data is None else data
        q, dq, ddq = _f(q), _f(dq), _f(ddq)
        if q.ndim == 1:
            return pin.rnea(pm, data, q, dq, ddq)
        out = np.empty(q.shape)
        for k in range(q.shape[0]):
            out[k] = pin.rnea(pm, data, q[k], dq[k], ddq[k])
        return out

    def forward_dynamics(self, q, dq, tau, data=None) -> np.ndarray:
        """q'' solving D q'' + C q' + G + F(q') = tau, shape (n,) (pin.aba).

        ``F`` uses sgn(0) = 0, i.e. no stiction at rest: for the stick/slip behaviour use
        :mod:`tvsl_control.core.sim.integrate`. Subtract a disturbance from ``tau`` first.
        """
        dq = _f(dq)
        tau = _f(tau) - self.friction_torque(dq)
        return pin.aba(self.pin_model, self._data if data is None else data, _f(q), dq, tau)

    def kinetic_energy(self, q, dq, data=None) -> float:
        """dq^T D(q) dq / 2 [J]."""
        return float(pin.computeKineticEnergy(self.pin_model,
                                              self._data if data is None else data, _f(q),
                                              _f(dq)))

    def potential_energy(self, q, data=None) -> float:
        """Gravitational potential energy [J] (zero with every link's centre of mass at z = 0)."""
        return float(pin.computePotentialEnergy(self.pin_model,
                                                self._data if data is None else data, _f(q)))


class NominalModel:
    """The controller's estimate of an :class:`ArmModel`: ``D^ = a D``, ``C^ = b C``,
    ``G^ = c G``, ``F^ = f F`` with ``(a, b, c, f)`` the fields of :class:`ModelScale`.

    Same call signatures as :class:`ArmModel` for ``inertia``, ``coriolis``, ``gravity``,
    ``nonlinear`` (= C^ dq + G^), ``friction_torque``, ``inverse_dynamics``,
    ``inertia_and_bias``, ``create_data``; attributes ``n``, ``joint_names``, ``name``,
    ``scale``, ``base`` (the ArmModel), ``effort_limits``, ``gravity_acceleration``: a
    :class:`~tvsl_control.core.dynamics.interface.ControllerModel`.
    """

    __slots__ = ('base', 'scale', 'name', 'n', 'joint_names', 'joint_types', 'effort_limits',
                 'gravity_acceleration', '_a', '_b', '_c', '_f', '_same', '_fac')

    def __init__(self, base: ArmModel, scale: ModelScale | None = None):
        scale = ModelScale() if scale is None else scale
        if not isinstance(scale, ModelScale):
            raise ModelError(f'scale must be a ModelScale, got {type(scale).__name__}')
        s = object.__setattr__
        s(self, 'base', base)
        s(self, 'scale', scale)
        s(self, 'name', base.name)
        s(self, 'n', base.n)
        s(self, 'joint_names', base.joint_names)
        s(self, 'joint_types', base.joint_types)
        s(self, 'effort_limits', base.effort_limits)
        s(self, 'gravity_acceleration', base.gravity_acceleration)
        s(self, '_a', scale.inertia)
        s(self, '_b', scale.coriolis)
        s(self, '_c', scale.gravity)
        s(self, '_f', scale.friction)
        s(self, '_same', scale.coriolis == scale.gravity)
        # the factors as arrays for inertia_and_bias: array * array costs 0.21 us on a
        # 3-vector, float * array 0.34 us, and the products are the same numbers
        n = base.n
        fac = (np.full((n, n), scale.inertia), np.full(n, scale.coriolis),
               np.full(n, scale.gravity), np.full(n, scale.friction))
        for a in fac:
            a.setflags(write=False)
        s(self, '_fac', fac)

    def __setattr__(self, key, value):
        raise AttributeError('NominalModel is immutable')

    def __repr__(self):
        return f'NominalModel({self.name!r}, {self.scale})'

    def create_data(self):
        return self.base.create_data()

    def inertia(self, q, data=None) -> np.ndarray:
        """D^(q) = scale.inertia D(q), shape (n, n)."""
        M = self.base.inertia(q, data)
        if self._a != 1.0:
            M *= self._a
        return M

    def coriolis(self, q, dq, data=None) -> np.ndarray:
        """C^(q, dq) = scale.coriolis C(q, dq), shape (n, n)."""
        C = self.base.coriolis(q, dq, data)
        if self._b != 1.0:
            C *= self._b
        return C

    def gravity(self, q, data=None) -> np.ndarray:
        """G^(q) = scale.gravity G(q), shape (n,)."""
        G = self.base.gravity(q, data)
        if self._c != 1.0:
            G *= self._c
        return G

    def nonlinear(self, q, dq, data=None) -> np.ndarray:
        """C^ dq + G^, shape (n,)."""
        h = self.base.nonlinear(q, dq, data)
        if self._same:
            if self._b != 1.0:
                h *= self._b
            return h
        G = self.base.gravity(q, data)
        return self._b * (h - G) + self._c * G

    def inverse_dynamics(self, q, dq, ddq, data=None) -> np.ndarray:
        """D^ ddq + C^ dq + G^ (no friction), shape of ``q``: (n,) or (N, n) rows.

        With a = b = c one RNEA scaled; otherwise a RNEA(q, 0, ddq) + b RNEA(q, dq, 0)
        + (c - a - b) G(q) (= a D ddq + b C dq + c G)."""
        a, b, c = self._a, self._b, self._c
        base = self.base
        if a == b == c:
            out = base.inverse_dynamics(q, dq, ddq, data)
            if a != 1.0:
                out *= a
            return out
        pm, data = base.pin_model, base._data if data is None else data
        q, dq, ddq = _f(q), _f(dq), _f(ddq)
        z = np.zeros(base.n)

        def one(qk, dqk, ddqk):
            return (a * pin.rnea(pm, data, qk, z, ddqk) + b * pin.rnea(pm, data, qk, dqk, z)
                    + (c - a - b) * pin.computeGeneralizedGravity(pm, data, qk))
        if q.ndim == 1:
            return one(q, dq, ddq)
        out = np.empty(q.shape)
        for k in range(q.shape[0]):
            out[k] = one(q[k], dq[k], ddq[k])
        return out

    def friction_torque(self, dq) -> np.ndarray:
        """F^(dq) = scale.friction F(dq), shape (n,)."""
        F = self.base.friction_torque(dq)
        if self._f != 1.0:
            F *= self._f
        return F

    def inertia_and_bias(self, q, dq, data=None):
        """(D^, C^ dq + G^ + F^): ``inertia`` and ``nonlinear + friction_torque`` in one call,
        the same arithmetic in the same order (bit for bit), for the laws' hot path."""
        base = self.base
        pm = base.pin_model
        data = base._data if data is None else data
        q, dq = _f(q), _f(dq)
        A, B, C, Fa = self._fac
        M = pin.crba(pm, data, q)
        if base._needs_sym:
            M = np.triu(M) + np.triu(M, 1).T
        if self._a != 1.0:
            M *= A
        h = pin.nonLinearEffects(pm, data, q, dq)
        if base._stat is None:
            # C^ dq + G^ + F^ per joint on Python floats: ~10 numpy calls on 3-vectors (~2.5 us)
            # become one loop (~0.6 us); the same IEEE operations in the same order. A factor
            # of 1.0 multiplies exactly, so the scale-free branches need no special case.
            b, c, f = self._b, self._c, self._f
            bias = []
            if self._same:
                for hi, vi, visc, coul in zip(h.tolist(), dq.tolist(), base._visc_l,
                                              base._coul_l):
                    # np.sign(v) * coul: +coul, -coul, or sign(+-0 or NaN) * coul
                    dry = coul if vi > 0.0 else (-coul if vi < 0.0 else _sign0(vi) * coul)
                    bias.append(hi * b + (visc * vi + dry) * f)
            else:
                G = pin.computeGeneralizedGravity(pm, data, q)
                for hi, gi, vi, visc, coul in zip(h.tolist(), G.tolist(), dq.tolist(),
                                                  base._visc_l, base._coul_l):
                    dry = coul if vi > 0.0 else (-coul if vi < 0.0 else _sign0(vi) * coul)
                    bias.append(b * (hi - gi) + c * gi + (visc * vi + dry) * f)
            return M, np.array(bias)
        if self._same:
            if self._b != 1.0:
                h *= B
        else:
            G = pin.computeGeneralizedGravity(pm, data, q)
            h = B * (h - G) + C * G
        F = base.friction_torque(dq)
        if self._f != 1.0:
            F *= Fa
        return M, h + F
