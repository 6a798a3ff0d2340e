"""The controller's stop command: what it leaves applied when it stops commanding.

A ros2_control forward controller (JointGroupEffortController) keeps applying the last command it
received, for ever. So the last command smc_controller sends -- on deactivate, on shutdown
(SIGINT, SIGTERM, an exception in the node) and on a state timeout -- is chosen on purpose:

``zero``
    u = 0: torque off. An arm without brakes falls under gravity.
``hold``
    u = clip(G^(q_held), +-effort_limits): the nominal model's gravity torque at the last
    measured position q_held. It is one constant torque (nothing is commanded after it), so it
    can contain no feedback: a PD term around q_held would be frozen at its value at the stop,
    which is zero at rest and a wrong, un-updated push otherwise, and damping needs the velocity
    of later states. With an exact model and the arm at rest the arm stays where it was; with
    model error (D^, G^ scaled, an unmodelled payload) the residual gravity torque G - G^ moves
    it, slowly for a good model. On an arm with no gravity load at its joints (a horizontal
    SCARA's revolute joints) both are the same zero torque. The robot side still needs its own
    fallback for the case no command can be sent at all (SIGKILL, a crash of the machine, a cut
    network): a command timeout in the hardware interface.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.interface import ArmDynamics

STOP_ACTIONS = ('zero', 'hold')


class StopActionError(ValueError):
    """An unknown stop action, or a held position that does not fit the model."""


@dataclass(frozen=True)
class StopCommand:
    """The command published when the controller stops commanding.

    Attributes
    ----------
    u : numpy.ndarray
        torque [N m | N] per joint, finite.
    action : str
        'zero' or 'hold'.
    q_held : numpy.ndarray or None
        the position [rad | m] whose gravity torque is held ('hold' only).
    saturated : numpy.ndarray
        bool per joint: the gravity torque was clipped at the effort limit.
    """

    u: np.ndarray
    action: str
    q_held: np.ndarray | None
    saturated: np.ndarray


def stop_command(action: str, model: ArmDynamics, q=None, effort_limits=None) -> StopCommand:
    """The stop command of `action` for the nominal `model` at the last measured position `q`.

    Parameters
    ----------
    action : {'zero', 'hold'}
    model : ArmDynamics
        the controller's nominal model (D^, C^, G^ as scaled; ``n`` and ``gravity`` used).
    q : array_like or None
        last measured position [rad | m]; None (no state seen yet): zero torque whatever
        `action` is, since no position is known to hold.
    effort_limits : array_like or None
        |u_i| <= effort_limits[i] [N m | N]; None or empty: no limit. One value applies to
        every joint.

    Raises
    ------
    StopActionError
        an unknown action, a `q` of the wrong length or not finite.
    """
    if action not in STOP_ACTIONS:
        raise StopActionError(f"stop_action = {action!r} must be one of: {', '.join(STOP_ACTIONS)}")
    n = model.n
    none = np.zeros(n, dtype=bool)
    if action == 'zero' or q is None:
        return StopCommand(np.zeros(n), action, None, none)
    q = np.array(q, dtype=float)
    if q.shape != (n,) or not np.isfinite(q).all():
        raise StopActionError(f'held position {q.tolist()} must be {n} finite values')
    g = np.asarray(model.gravity(q), dtype=float)
    lim = np.asarray([] if effort_limits is None else effort_limits, dtype=float)
    if lim.size == 0:
        return StopCommand(g, action, q, none)
    lim = np.broadcast_to(lim, (n,)) if lim.size == 1 else lim
    if lim.shape != (n,):
        raise StopActionError(f'effort_limits has {lim.size} values, expected 1 or {n}')
    u = np.clip(g, -lim, lim)
    return StopCommand(u, action, q, np.abs(g) > lim)
