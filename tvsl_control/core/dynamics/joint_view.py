"""The controller's view of a URDF arm through its ``joints`` parameter.

A ros2_control JointGroupEffortController names its joints (``joints``) in an order of its
own, and often only some of the robot's (an arm without its gripper). :class:`JointView` is the
one place that maps between that list and the model:

* order: every per-joint vector the law sees (q, dq, torque, limits) is in ``joints`` order;
  the dynamics are evaluated in the model's order and permuted at this boundary
  (``D_joints = D_model[p][:, p]``, ``h_joints = h_model[p]``);
* subset: the joints of the model that are not in ``joints`` are locked where they were
  measured (:meth:`JointView.lock`), through Pinocchio's reduced model
  (``pin.buildReducedModel``). It is rebuilt when a locked joint has moved by more than
  :data:`LOCK_TOLERANCE` since the last build: D and G depend on the locked positions smoothly
  (first order), so 1e-3 rad (or m) of drift is a relative model error of order 1e-3, far
  inside what the laws absorb (the discrete TVSL's observer, the switching gains), and a
  gripper that holds still costs no rebuild at all (a build takes ~0.1-1 ms).

Without a permutation or a subset the controller uses the plain
:class:`~tvsl_control.core.dynamics.model.NominalModel` (no extra cost on the hot path).

The plant's hold of the joints outside *its* ``joints`` is position_hold.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .friction import Friction
from .interface import ControllerModel
from .model import ArmModel, ModelScale, NominalModel

__all__ = ['LOCK_TOLERANCE', 'JointView', 'JointLimits', 'joint_limits', 'resolve_joints',
           'continuous_mask']

LOCK_TOLERANCE = 1e-3
"""Largest drift [rad or m] of a locked joint before the reduced model is rebuilt (docstring)."""


def resolve_joints(names, model, what: str = 'joints') -> tuple[int, ...]:
    """Indices into ``model.joint_names`` of ``names`` (empty: all, the model's order).

    Raises
    ------
    ModelError
        A name that is not a joint of the model, or a name given twice.
    """
    names = tuple(names)
    if not names:
        return tuple(range(model.n))
    if len(set(names)) != len(names):
        raise ModelError(f'{what} = {list(names)} has duplicate names')
    unknown = [j for j in names if j not in model.joint_names]
    if unknown:
        raise ModelError(f'{what}: {unknown} not joints of {model.name} (its joints: '
                         f'{list(model.joint_names)})')
    return tuple(model.joint_names.index(j) for j in names)


@dataclass(frozen=True)
class JointLimits:
    """The URDF's limits per controlled joint (in ``joints`` order); inf where none.

    lower, upper [rad | m]; effort [N m | N]; velocity [rad/s | m/s].
    """

    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray


def _arm(model: ControllerModel) -> ArmModel:
    """The whole ArmModel behind a controller model (a JointView's ``full``, else ``base``)."""
    if isinstance(model, JointView):
        return model.full
    return model.base


def joint_limits(model: ControllerModel) -> JointLimits:
    """The limits of a controller model (NominalModel, JointView or ArmModel), joints order."""
    if isinstance(model, JointView):
        return model.limits
    arm = _arm(model)
    return JointLimits(arm.position_lower, arm.position_upper, arm.effort_limits,
                       arm.velocity_limits)


def continuous_mask(model: ControllerModel) -> np.ndarray:
    """True per controlled joint (joints order) that is a URDF continuous joint."""
    if isinstance(model, JointView):
        return model.continuous
    return _arm(model).continuous


class JointView:
    """A controller model in the order and subset of ``joints`` (module docstring).

    Same calls as :class:`~tvsl_control.core.dynamics.model.NominalModel` (``inertia``, ``coriolis``,
    ``gravity``, ``nonlinear``, ``friction_torque``, ``inverse_dynamics``, ``inertia_and_bias``,
    ``create_data``) on vectors in ``joints`` order: a
    :class:`~tvsl_control.core.dynamics.interface.ControllerModel`. The view keeps one
    Pinocchio Data per build of the reduced model and uses it whatever ``data`` is passed (so
    a law's Data stays valid across rebuilds); like the nominal model's own scratch Data it is
    for one thread (one node).

    Parameters
    ----------
    base : ArmModel
        The whole arm (with friction, per model joint).
    scale : ModelScale
        The estimates' factors (D^ = a D ...), applied to the reduced model.
    joints : sequence of str
        The controlled joints, in the order of the command's data.
    """

    def __init__(self, base: ArmModel, scale: ModelScale | None, joints):
        idx = resolve_joints(joints, base)
        self.full = base
        self.scale = ModelScale() if scale is None else scale
        self.name = base.name
        self.joint_names = tuple(base.joint_names[i] for i in idx)
        self.n = len(idx)
        self.joint_types = tuple(base.joint_types[i] for i in idx)
        self.gravity_acceleration = base.gravity_acceleration
        active = sorted(idx)
        self.locked_names = tuple(j for i, j in enumerate(base.joint_names) if i not in idx)
        self._locked_idx = np.array([i for i in range(base.n) if i not in idx], dtype=int)
        self._active_idx = np.array(active, dtype=int)
        p = np.array([active.index(i) for i in idx], dtype=int)  # x_joints = x_active[p]
        self._p = p
        self._inv = np.argsort(p)  # x_active = x_joints[inv]
        self._ix = np.ix_(p, p)
        self.permuted = not np.array_equal(p, np.arange(self.n))
        sel = np.array(idx, dtype=int)

        def ro(a):
            a = np.array(a)[sel]
            a.setflags(write=False)
            return a
        self.limits = JointLimits(ro(base.position_lower), ro(base.position_upper),
                                  ro(base.effort_limits), ro(base.velocity_limits))
        self.effort_limits = self.limits.effort
        self.continuous = ro(base.continuous)
        fr = base.friction
        a = self._active_idx
        self._friction = Friction(fr.viscous[a], fr.coulomb[a],
                                  None if fr.static is None else fr.static[a],
                                  fr.stribeck_velocity)
        self._locked_at = None
        self.builds = 0
        # until a state is measured: locked at 0 where the limits allow it, else the nearer one
        lo, hi = base.position_lower[self._locked_idx], base.position_upper[self._locked_idx]
        self.lock(np.clip(np.zeros(self._locked_idx.size), lo, hi))

    def __repr__(self):
        return (f'JointView({self.name!r}, joints={list(self.joint_names)}, '
                f'locked={list(self.locked_names)})')

    @property
    def locked_positions(self) -> np.ndarray:
        """Where the locked joints are held in the current reduced model [rad | m]."""
        return self._locked_at.copy()

    def lock(self, q_locked) -> bool:
        """Lock the joints not in ``joints`` at ``q_locked`` (the model's order of the locked
        joints, :attr:`locked_names`); rebuilds the reduced model if any moved by more than
        :data:`LOCK_TOLERANCE` since the last build. True if it was rebuilt."""
        if self._locked_at is not None:
            # per joint on floats: a gripper has one or two, numpy's max(abs()) costs ~3 us
            # (tolist: numpy scalars out of an array would make each operation a slow one)
            now = q_locked.tolist() if type(q_locked) is np.ndarray else q_locked
            for x, y in zip(now, self._locked_list):
                if not abs(x - y) <= LOCK_TOLERANCE:
                    break
            else:
                return False
        q_locked = np.asarray(q_locked, dtype=float)
        base = self.full
        if self._locked_idx.size == 0:
            arm = base
        else:
            ref = np.zeros(base.n)
            ref[self._locked_idx] = q_locked
            pm = pin.buildReducedModel(base.pin_model, [int(i) + 1 for i in self._locked_idx],
                                       ref)
            arm = ArmModel(pm, name=base.name, gravity=base.gravity_acceleration,
                           friction=self._friction, urdf_path=base.urdf_path)
        self._nominal = NominalModel(arm, self.scale)
        self._data = arm.create_data()
        self._locked_at = q_locked.copy()
        self._locked_list = q_locked.tolist()
        self.builds += 1
        return True

    @property
    def base(self) -> ArmModel:
        """The reduced arm in use (model order of the controlled joints)."""
        return self._nominal.base

    def create_data(self):
        return self._data

    # ------------------------------------------------------------------ dynamics, joints order
    def _m(self, x):
        return np.asarray(x, dtype=float)[self._inv]

    def inertia(self, q, data=None) -> np.ndarray:
        if not self.permuted:
            return self._nominal.inertia(q, self._data)
        return self._nominal.inertia(self._m(q), self._data)[self._ix]

    def coriolis(self, q, dq, data=None) -> np.ndarray:
        if not self.permuted:
            return self._nominal.coriolis(q, dq, self._data)
        return self._nominal.coriolis(self._m(q), self._m(dq), self._data)[self._ix]

    def gravity(self, q, data=None) -> np.ndarray:
        if not self.permuted:
            return self._nominal.gravity(q, self._data)
        return self._nominal.gravity(self._m(q), self._data)[self._p]

    def nonlinear(self, q, dq, data=None) -> np.ndarray:
        if not self.permuted:
            return self._nominal.nonlinear(q, dq, self._data)
        return self._nominal.nonlinear(self._m(q), self._m(dq), self._data)[self._p]

    def friction_torque(self, dq) -> np.ndarray:
        """F^(dq), shape of ``dq``: (n,) or (N, n) rows (the torque design's)."""
        if not self.permuted:
            return self._nominal.friction_torque(dq)
        dq = np.asarray(dq, dtype=float)[..., self._inv]
        return self._nominal.friction_torque(dq)[..., self._p]

    def inverse_dynamics(self, q, dq, ddq, data=None) -> np.ndarray:
        """D^ ddq + C^ dq + G^ (no friction), shape of ``q``: (n,) or (N, n) rows."""
        if not self.permuted:
            return self._nominal.inverse_dynamics(q, dq, ddq, self._data)
        q, dq, ddq = (np.asarray(x, dtype=float)[..., self._inv] for x in (q, dq, ddq))
        return self._nominal.inverse_dynamics(q, dq, ddq, self._data)[..., self._p]

    def inertia_and_bias(self, q, dq, data=None):
        if not self.permuted:  # a subset in the model's order: no copies on the hot path
            return self._nominal.inertia_and_bias(q, dq, self._data)
        M, b = self._nominal.inertia_and_bias(self._m(q), self._m(dq), self._data)
        return M[self._ix], b[self._p]
