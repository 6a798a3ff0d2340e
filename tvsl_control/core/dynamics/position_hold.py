"""The plant's hold of the joints it does not take commands for: a critically damped position
hold from the arm's own model.

:func:`hold_torque` is what arm_sim (core/sim/plant.py) applies to the joints that are not in
*its* ``joints`` (a gripper's own controller holding it) and on a command timeout with
``timeout_action: hold``. The controller's view of a joint subset is joint_view.py.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ['hold_torque']


def hold_torque(model, data, q, dq, q_hold, omega: float, rows=None) -> np.ndarray:
    """A critically damped position hold from the arm's own model [N m | N], shape (n,).

    ``u = C dq + G - D (2 w dq + w^2 (q - q_hold))`` on the held joints: with ``rows`` (indices
    of the held joints) only those rows are returned non-zero and only their own errors enter
    (``u_h = h_h - D_hh z_h``), so a gripper held this way is not driven by the arm's motion
    (it feels it only through the coupling D_ha of the arm's acceleration, and returns).
    """
    dq = np.asarray(dq, dtype=float)
    z = 2.0 * omega * dq + omega * omega * (np.asarray(q, dtype=float) - np.asarray(q_hold))
    pm = model.pin_model
    data = model._data if data is None else data  # the ArmModel's own scratch, as its methods
    # one inverse dynamics instead of C dq + G and D: rnea(q, dq, a) = D a + C dq + G, so
    # a = -z gives h - D z, and a = -z on the held rows only (0 on the others) gives
    # h_h - D_hh z_h on those rows (a 48-joint TIAGo: one RNEA ~20 us, not NLE + CRBA ~50 us)
    if rows is None:
        return pin.rnea(pm, data, np.asarray(q, dtype=float), dq, -z)
    rows = np.asarray(rows, dtype=int)
    u = np.zeros(model.n)
    if rows.size:
        a = np.zeros(model.n)
        a[rows] = -z[rows]
        u[rows] = pin.rnea(pm, data, np.asarray(q, dtype=float), dq, a)[rows]
    return u
