"""THE plant: one simulated arm stepped over sample periods, whoever drives it.

arm_sim (behind DDS, lockstep or real time) and the in-process loop (:func:`.sim.simulate`)
step the same object, so the two see one behaviour:

* **integration** over [t_k, t_k + T] with the torque held (zero-order hold), in pieces when a
  command takes effect within the step (:mod:`.command_timing`, :mod:`.integrate`);
* **command timing and delay**: the commands in flight are a :class:`CommandSchedule`
  (``command_delay`` d periods on top of where each takes effect); until the first command
  took effect the **brakes** hold the arm (the state does not move, the torque is 0);
* **held joints**: a command's data[i] drives the model joint ``commanded[i]`` (arm_sim's
  ``joints``); the other joints (a gripper) are held where they start by a critically damped
  hold from the arm's own model, w = :data:`GRIPPER_HOLD_OMEGA` (:func:`.position_hold.hold_torque`),
  as a gripper's own controller would; the torque is saturated at ``effort_limits`` (per model
  joint) after that;
* **end stops** at the URDF's position limits (:mod:`.end_stop`: inelastic, the position
  clamped and the velocity into the limit zeroed);
* **divergence**: a non-finite or absurd state raises :class:`PlantDiverged` naming the joints
  (the state is not taken);
* **timeout action**: given ``last_command`` (the states published when the newest command
  arrived), more than ``command_timeout`` periods without one apply ``timeout_action``:
  ``zero`` torque, or ``hold`` (C dq + G - D (2 w dq + w^2 (q - q_hold)), w =
  :data:`HOLD_OMEGA`, q_hold where the timeout began).

Pure numpy + Pinocchio, no threads: a node that swaps parameters from another thread does it
through :meth:`Plant.retune`, one attribute assignment read once per step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .command_timing import CommandSchedule, Piece, integrate_pieces, whole_step
from .end_stop import EndStops, divergence
from .integrate import DEFAULT_MAX_SUBSTEP
from ..dynamics.position_hold import hold_torque

__all__ = ['Plant', 'PlantStep', 'PlantDiverged', 'HOLD_OMEGA', 'GRIPPER_HOLD_OMEGA',
           'TIMEOUT_ACTIONS']

HOLD_OMEGA = 20.0
"""rad/s: ``timeout_action`` 'hold' is a critically damped position hold."""
GRIPPER_HOLD_OMEGA = 50.0
"""rad/s: the joints not commanded (a gripper) are held stiffly where they start, as a gripper's
own controller would; at T = 2 ms w T = 0.1, well inside the sampled hold's stability."""
TIMEOUT_ACTIONS = ('zero', 'hold')


class PlantDiverged(ValueError):
    """The simulated state left the model's domain (the message names the joints)."""


@dataclass(frozen=True)
class PlantStep:
    """What one :meth:`Plant.advance` did besides moving the state.

    delays : list of float
        Measured delays [s] of the commands that took effect (:class:`CommandSchedule`).
    stops : ndarray of int or None
        Model indices of the joints that ended the step on an end stop.
    timeout : str or None
        'began' when this step started the timeout action, 'ended' when commands came back.
    """

    delays: list
    stops: np.ndarray | None
    timeout: str | None


def _config(model, disturbance, effort_limits):
    """(model, data, disturbance or None, limits or None): what one step reads, at once."""
    amp = getattr(disturbance, 'amplitude', None)
    dist = None if disturbance is None or (amp is not None and not np.any(amp)) else disturbance
    lim = None if effort_limits is None or not np.any(np.isfinite(effort_limits)) else \
        np.asarray(effort_limits, dtype=float)
    return model, model.create_data(), dist, lim


class Plant:
    """The simulated arm (module docstring); its state is ``k``, ``q``, ``dq``, ``effort``.

    Parameters
    ----------
    model : ArmModel
        The true arm (with its friction).
    sample_time : float
        T [s].
    q0, dq0 : array_like, shape (n,)
        Initial state in the model's order [rad | m, rad/s | m/s]; dq0 defaults to rest.
    commanded : sequence of int, optional
        Model indices driven by a command's data, in its order (default: all, model order).
    disturbance : callable, optional
        d(t) [N m] added to the plant (a zero-amplitude `Disturbance` counts as none).
    effort_limits : array_like, shape (n,), optional
        The held torque is clipped to +-limit per model joint (inf: none).
    substeps : int, optional
        RK4 sub-steps per period (default ``ceil(T / 1 ms)``, integrate's).
    command_delay : int
        d [periods] every command takes effect later (:class:`CommandSchedule`).
    command_timeout : int, optional
        Periods without a command before ``timeout_action`` applies (None: never).
    timeout_action : str
        'zero' or 'hold'.
    """

    def __init__(self, model, sample_time: float, q0, dq0=None, *, commanded=None,
                 disturbance=None, effort_limits=None, substeps: int | None = None,
                 command_delay: int = 0, command_timeout: int | None = None,
                 timeout_action: str = 'zero'):
        self.T = float(sample_time)
        if not (self.T > 0.0 and math.isfinite(self.T)):
            raise ValueError(f'sample_time must be > 0, got {sample_time}')
        n = model.n
        self.n = n
        self.names = tuple(model.joint_names)
        self.substeps = max(1, math.ceil(self.T / DEFAULT_MAX_SUBSTEP - 1e-9)) \
            if substeps is None else int(substeps)
        if self.substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps}')
        self.schedule = CommandSchedule(self.T, command_delay)
        self._cfg = _config(model, disturbance, effort_limits)
        self.stops = EndStops(model.position_lower, model.position_upper)
        self.stop_steps = np.zeros(n, dtype=np.int64)  # steps each joint ended on a stop
        cmd = tuple(range(n)) if commanded is None else tuple(int(i) for i in commanded)
        self.commanded = np.array(cmd, dtype=int)
        self.n_cmd = self.commanded.size
        self.held = np.array([i for i in range(n) if i not in cmd], dtype=int)
        self.mapped = self.held.size > 0 or not np.array_equal(self.commanded, np.arange(n))
        self.command_timeout = None if command_timeout is None else int(command_timeout)
        self.timeout_action = timeout_action
        self.k = 0
        self.q = np.array(q0, dtype=float)
        self.dq = np.zeros(n) if dq0 is None else np.array(dq0, dtype=float)
        if self.q.shape != (n,) or self.dq.shape != (n,):
            raise ValueError(f'q0, dq0 must have {n} values (the model\'s joints), got '
                             f'{self.q.shape}, {self.dq.shape}')
        self.q_held = self.q.copy()  # where the joints not commanded are held
        self.effort = np.zeros(n)    # torque held over the step that ended at state k
        self.timed_out = False
        self.hold_q = None           # timeout_action 'hold': where the arm is held

    # ------------------------------------------------------------------ settings
    @property
    def model(self):
        return self._cfg[0]

    @property
    def t(self) -> float:
        """Time of state k [s]."""
        return self.k * self.T

    def retune(self, model, disturbance=None, effort_limits=None, *,
               command_timeout: int | None = None, timeout_action: str | None = None) -> None:
        """New live settings, taken at the next step (one atomic swap: safe from another
        thread of the node; the stepping one reads them once per step)."""
        self._cfg = _config(model, disturbance, effort_limits)
        if command_timeout is not None:
            self.command_timeout = int(command_timeout)
        if timeout_action is not None:
            self.timeout_action = timeout_action

    # ------------------------------------------------------------------ commands
    def command(self, u, period: int | None = None, tau: float = 0.0,
                delay: float = 0.0) -> None:
        """`u` (data[i] for ``commanded[i]``) takes effect at t_{period + d} + tau; `period`
        defaults to k (the answer to the state just sampled); `delay` [s]: its measured delay
        before d (CommandSchedule.add)."""
        self.schedule.add(self.k if period is None else period, tau, u, delay)

    def _placed(self, hold, u):
        full = np.array(hold, dtype=float)
        full[self.commanded] = u
        return full

    def _safe_torque(self, model, data) -> np.ndarray:
        """What the timeout applies (commanded order): zeros, or the hold torque."""
        if self.timeout_action != 'hold':
            return np.zeros(self.n_cmd)
        u = hold_torque(model, data, self.q, self.dq, self.hold_q, HOLD_OMEGA)
        return u[self.commanded] if self.mapped else u

    # ------------------------------------------------------------------ stepping
    def advance(self, last_command: int | None = None) -> PlantStep:
        """Integrate state k -> k+1 with what the schedule holds over step k; PlantDiverged on
        a bad state (then nothing changes).

        `last_command`: the number of states published when the newest command arrived (real
        time), for the timeout action; None: no command yet, or no timeout (lockstep, in-process).
        """
        model, data, dist, lim = self._cfg
        pieces, delays = self.schedule.take(self.k)
        timeout = None
        if last_command is not None and self.command_timeout is not None:
            # counted in states published, not wall time: a stall of the plant's own driver
            # (no states went out) is no silence of the controller's
            if self.k - last_command > self.command_timeout:
                if not self.timed_out:
                    self.timed_out, timeout = True, 'began'
                    self.hold_q = self.q.copy()
                pieces = whole_step(self._safe_torque(model, data), self.T)
            elif self.timed_out:
                self.timed_out, timeout = False, 'ended'
        if self.mapped:  # data[i] of commanded[i] into the model's order, the others held
            hold = hold_torque(model, data, self.q, self.dq, self.q_held, GRIPPER_HOLD_OMEGA,
                               self.held)
            pieces = tuple(p if p.u is None else Piece(p.start, p.length,
                                                       self._placed(hold, p.u))
                           for p in pieces)
        t = self.k * self.T
        try:
            q, dq, u = integrate_pieces(model, data, self.q, self.dq, pieces, t, self.T,
                                        dist, self.substeps, lim)
        except Exception as exc:  # noqa: BLE001 -- whatever the integrator raises ends the run
            raise PlantDiverged(f'integration failed at t = {t:.6f} s: '
                                f'{type(exc).__name__}: {exc}') from None
        bad = divergence(self.names, q, dq, u, t + self.T)
        if bad is not None:
            raise PlantDiverged(bad)
        q, dq, hit = self.stops.apply(q, dq)  # the URDF's limits: inelastic end stops
        if hit is not None:
            self.stop_steps[hit] += 1
        self.k += 1
        self.q, self.dq, self.effort = q, dq, u
        return PlantStep(delays, hit, timeout)

    def final_torque(self) -> np.ndarray:
        """The torque (model order) in effect at the end of step k, without integrating it: a
        finite run's last sample (takes step k's commands from the schedule)."""
        model, data, dist, lim = self._cfg
        pieces, _ = self.schedule.take(self.k)
        u = pieces[-1].u
        if u is None:
            return np.zeros(self.n)
        if self.mapped:
            u = self._placed(hold_torque(model, data, self.q, self.dq, self.q_held,
                                         GRIPPER_HOLD_OMEGA, self.held), u)
        return np.asarray(u, dtype=float) if lim is None else np.clip(u, -lim, lim)
