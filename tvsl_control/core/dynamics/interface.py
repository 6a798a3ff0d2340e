"""What a law, a design and the batch plant need of an arm model: two `typing.Protocol` classes.

The arm is paper 001's eq. 1, ``D(q) q'' + C(q, q') q' + G(q) + F(q') + d(t) = u``. Units: SI,
revolute joints in rad, rad/s, rad/s^2, N m; prismatic joints in m, m/s, m/s^2, N.

:class:`ArmDynamics`
    The rigid-body terms D, C, G, F and the inverse dynamics of one arm. Every model satisfies
    it: :class:`~tvsl_control.core.dynamics.model.ArmModel` (Pinocchio, the true arm),
    :class:`~tvsl_control.core.dynamics.model.NominalModel` (the controller's scaled estimate),
    :class:`~tvsl_control.core.dynamics.joint_view.JointView` (the estimate in a ``joints``
    order and subset) and :class:`~tvsl_control.core.dynamics.closed_form.ClosedFormArm` (the
    papers' closed forms, vectorised over leading axes; what the batch plant integrates).
:class:`ControllerModel`
    What a law holds as its model (core/control/, core/design/torque.py, nodes/smc_controller):
    ArmDynamics plus names, effort limits, the scale of the estimate, the arm behind it and the
    fused ``inertia_and_bias`` of the hot path. ArmModel, NominalModel, JointView and the
    law-step benchmark's ``ClosedFormNominal`` satisfy it; a ClosedFormArm does not (no names,
    no limits: it is a plant, never a law's model).

The plant (core/sim/plant.py, integrate.py) takes the concrete ArmModel: it integrates
Pinocchio's ABA with friction events on the model's ``pin_model`` and ``friction``.

Both protocols are ``runtime_checkable``: ``isinstance(m, ControllerModel)`` checks that the
names exist, not their shapes; test/test_model_interface.py checks the results.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from .model import ArmModel, ModelScale

__all__ = ['ArmDynamics', 'ControllerModel']


@runtime_checkable
class ArmDynamics(Protocol):
    """D, C, G, F and inverse dynamics of an n-joint arm.

    ``q``, ``dq``, ``ddq`` are float arrays of shape (n,) [rad | m, /s, /s^2]; a ClosedFormArm
    also takes leading batch axes (..., n), and ``inverse_dynamics`` takes (N, n) rows on every
    model. ``data`` is the scratch space from :meth:`create_data` (one per thread; None: the
    model's own, not thread-safe). Every method returns a fresh array.

    Attributes
    ----------
    n : int
        Degrees of freedom.
    """

    n: int

    def create_data(self) -> Any:
        """Scratch space for the calls below (a ``pinocchio.Data``; None for a closed form)."""

    def inertia(self, q, data=None) -> np.ndarray:
        """D(q), shape (n, n), symmetric positive definite [kg m^2 | kg]."""

    def coriolis(self, q, dq, data=None) -> np.ndarray:
        """Christoffel C(q, dq), shape (n, n) [kg m^2/s]; D' - 2C is skew-symmetric."""

    def gravity(self, q, data=None) -> np.ndarray:
        """G(q), shape (n,) [N m | N]."""

    def nonlinear(self, q, dq, data=None) -> np.ndarray:
        """C(q, dq) dq + G(q), shape (n,) [N m | N]."""

    def friction_torque(self, dq) -> np.ndarray:
        """F(dq) of eq. 2 / 49 with sgn(0) = 0, shape of ``dq`` [N m | N] (zeros: no friction)."""

    def inverse_dynamics(self, q, dq, ddq, data=None) -> np.ndarray:
        """D(q) ddq + C(q, dq) dq + G(q) (Pinocchio's RNEA; no friction), shape of ``q``:
        (n,) for one state, (N, n) for N rows [N m | N]."""


@runtime_checkable
class ControllerModel(ArmDynamics, Protocol):
    """A law's model: :class:`ArmDynamics` in the law's joint order, plus what the laws and the
    designs read of it.

    Attributes
    ----------
    name : str
        The arm's name (messages, logs).
    joint_names : tuple of str
        The n joints, in the order of every per-joint vector the law sees.
    effort_limits : ndarray, shape (n,)
        |u_i| limits [N m | N], inf where none (the URDF's ``<limit effort>``).
    scale : ModelScale
        The factors of the estimate, D^ = a D, C^ = b C, G^ = c G, F^ = f F (all 1 for the arm
        itself).
    base : ArmModel
        The Pinocchio arm whose dynamics these are (itself for an ArmModel; a JointView's
        reduced arm, in model order): its URDF limits and unscaled friction.
    """

    name: str
    joint_names: tuple
    effort_limits: np.ndarray
    scale: 'ModelScale'
    base: 'ArmModel'

    def inertia_and_bias(self, q, dq, data=None) -> tuple:
        """(D(q), C(q, dq) dq + G(q) + F(dq)): shapes (n, n) and (n,), the numbers of
        ``inertia`` and ``nonlinear + friction_torque`` in one call (the laws' hot path)."""
