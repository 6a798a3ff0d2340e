r"""Commands that take effect late: the record of commands in flight, and the state they lead to.

A controller on the far side of a topic from a ros2_control robot sees its answer to the state
sampled at t_k held over [t_k+d, t_k+d+1]: d = 1 from the controller manager's read -> update ->
write cycle alone, more when the network is late. ``command_delay`` (d, whole periods) is the
delay a law compensates: at t_k it knows the state x_k and the d commands it sent before that
the plant has not applied yet, answers to the states k-d .. k-1 (held over [t_k, t_k+1] ..
[t_k+d-1, t_k+d]). From those it predicts the state at t_k + d T, when its new command takes
effect, on its nominal model (D^ ddq + C^ dq + G^ + F^ + w^ = u, with the lumped-error estimate
w^ where the law has one), and answers that predicted state.

Two models of a period, each consistent with the law that uses it:

- ``rk4`` (the laws as printed, the DSMC laws): `substeps` RK4 steps of the nominal dynamics,
  the plant's own integrator (integrate.py) without its friction events. On the nominal model
  without disturbance the prediction is exact to the integration error, so a delayed loop then
  behaves as the undelayed one shifted by d T;
- ``mean_acceleration`` (the discrete TVSL): the constant acceleration a = D^(q)^-1 (u - n^ - w^)
  over the period, dq += T a, q += T dq + T^2 a / 2 -- the model the law steers with and its
  observer measures w^ against (observer.py: w^ is the torque the nominal model's *mean*
  acceleration over a step leaves unexplained, the integration's own O(T jerk) included). With
  that w^ the predicted velocity is exact for a constant lumped error; RK4 with it would count
  the discretisation part twice.

Model error and disturbance enter as a prediction error; the discrete TVSL corrects that through
its observer (tvsl_discrete.py), the laws as printed and the DSMC laws through their switching
term.

A slot whose command is ``None`` (the motion's first d steps: nothing of this controller is
held yet, arm_sim holds the arm on its brakes; or after a state timeout) is predicted as the
state held where it is.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from ..design.errors import DesignError
from .law import control_output, model_dynamics
from ..dynamics.interface import ControllerModel


def check_delay(delay) -> int:
    """``command_delay`` as an int >= 0 (DesignError naming the rule otherwise)."""
    try:
        d = int(delay)
    except (TypeError, ValueError):
        raise DesignError(f'command_delay = {delay!r} must be a whole number of periods') \
            from None
    if d != delay or d < 0:
        raise DesignError(f'command_delay = {delay!r} must be a whole number of periods >= 0')
    return d


class InFlight:
    """The last `delay` commands sent, oldest first: ``held()`` is the one the plant holds now.

    Parameters
    ----------
    delay : int
        d [periods].
    """

    __slots__ = ('delay', '_q')

    def __init__(self, delay: int):
        self.delay = check_delay(delay)
        self._q = deque([None] * self.delay, maxlen=self.delay) if self.delay else None

    def clear(self) -> None:
        """Forget what was sent (after a gap: what the plant held is not known)."""
        if self.delay:
            self._q.extend([None] * self.delay)

    def commands(self) -> tuple:
        """The commands to be held over [t_k, t_k+1] .. [t_k+d-1, t_k+d] (None: nothing)."""
        return tuple(self._q) if self.delay else ()

    def sent(self, u) -> None:
        """Record the command just sent (it takes effect d periods from now)."""
        if self.delay:
            self._q.append(u)


class HoldLength:
    """How many periods the plant holds each command of a law, as the law can tell it.

    A loaded host holds a command for several periods: the controller answers late, so its next
    command misses the plant's period (a stale step), or it answers only the newest of several
    states. A law that steers the next sample onto its line (the discrete TVSL) asks for an
    acceleration sized for one period; held L periods it corrects L times as much, and a fast
    steering (s -> rho s per period, rho = 0.5) then overshoots for L > 2 / (1 - rho) = 4 and
    diverges when that repeats (the loaded-host traces of core/sim/timing_trace.py). The law sees
    two things: the stamps of the states it answers (a gap of G periods: its commands cannot
    change faster than every G periods) and ``applied`` (joint_states.effort, the torque held
    over the step that ended at the state): unchanged from its previous state, the plant has
    held one command across both. ``update`` takes them per answered state and returns L >= 1
    (periods): the longest hold seen lately, forgotten towards 1 with `forget` per period.
    A loop that holds every command one period keeps L = 1 exactly.

    Parameters
    ----------
    sample_time : float
        T [s].
    forget : float
        Per period, the excess L - 1 is multiplied by this (0.9: a 50-period hold is
        forgotten to 2 in 37 periods). Chosen on paper 000's example, T = 1 ms, under the
        recorded loaded-host traces: 0.8 lets the ITAE of one reach +14 %, 0.7 diverges; 0.98
        steers so slowly after a long hold that it costs +6 to +12 %.
    """

    __slots__ = ('T', 'forget', 'value', '_t', '_applied', '_run')

    def __init__(self, sample_time: float, forget: float = 0.9):
        self.T = float(sample_time)
        self.forget = float(forget)
        self.value = 1.0
        self.reset()

    def reset(self) -> None:
        """Forget the last state (a gap the caller handles: after a state timeout); L stays."""
        self._t = None
        self._applied = None
        self._run = 0.0

    def update(self, t: float, applied, ambiguous: bool = False) -> float:
        """The state of time t [s] answered, `applied` the torque held over the step that
        ended there (a list; None: not known, not this law's); `ambiguous`: the law itself
        sent equal commands lately (saturated at its effort limits), so an unchanged `applied`
        is no hold. Returns L [periods]."""
        prev_t, self._t = self._t, t
        if prev_t is None:
            self._applied = applied
            return self.value
        gap = (t - prev_t) / self.T
        if not gap > 0.0 or gap != gap:  # a clock that jumped back: no measure
            self._applied = None
            return self.value
        gap = max(round(gap), 1)
        if applied is not None and not ambiguous and applied == self._applied:
            self._run += gap   # one command held across both states
        else:
            self._run = gap    # what was held changed within the gap (at most gap ago)
        self._applied = applied
        v = self.value
        if v != 1.0:
            v = 1.0 + (v - 1.0) * self.forget ** gap
        if self._run > v:
            v = float(self._run)
        self.value = v
        return v


class Predictor:
    """x(t_k) -> x(t_k + d T) on a nominal model, the in-flight commands held period by period.

    Parameters
    ----------
    model : ControllerModel
        The controller's model.
    data : pinocchio.Data
        Scratch data for `model` (the law's own).
    sample_time : float
        T [s].
    substeps : int
        RK4 steps per period; 0: the ``mean_acceleration`` model (module docstring).
    """

    def __init__(self, model: ControllerModel, data, sample_time: float, substeps: int = 1):
        self._dyn = model_dynamics(model, data)
        self.T = float(sample_time)
        self.substeps = int(substeps)
        if self.substeps < 0:
            raise DesignError(f'prediction substeps = {substeps!r} must be >= 0')

    def _acc(self, q, dq, u, lumped, scale=1.0):
        D, bias = self._dyn(q, dq)
        rhs = u - bias if lumped is None else u - bias - lumped
        a = np.linalg.solve(D, rhs)
        return a if scale == 1.0 else a / scale

    def period(self, q, dq, u, lumped=None, inertia_scale: float = 1.0):
        """(q, dq) one period on, `u` held [N m] (None: held where it is); the model's inertia
        taken as `inertia_scale` D^ (core/control/inertia_estimate.py)."""
        if u is None:
            return q, dq
        g = inertia_scale
        acc = self._acc
        if self.substeps == 0:
            T = self.T
            a = acc(q, dq, u, lumped, g)
            return q + T * dq + (0.5 * T * T) * a, dq + T * a
        h = self.T / self.substeps
        for _ in range(self.substeps):
            k1v = acc(q, dq, u, lumped, g)
            k2q = dq + 0.5 * h * k1v
            k2v = acc(q + 0.5 * h * dq, k2q, u, lumped, g)
            k3q = dq + 0.5 * h * k2v
            k3v = acc(q + 0.5 * h * k2q, k3q, u, lumped, g)
            k4q = dq + h * k3v
            k4v = acc(q + h * k3q, k4q, u, lumped, g)
            q = q + (h / 6.0) * (dq + 2.0 * k2q + 2.0 * k3q + k4q)
            dq = dq + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        return q, dq

    def predict(self, q, dq, commands, lumped=None, inertia_scale: float = 1.0):
        """(q, dq) after the `commands` (oldest first), one period each."""
        for u in commands:
            q, dq = self.period(q, dq, u, lumped, inertia_scale)
        return q, dq


class DelayCompensated:
    """Any law (``start``, ``step``) answering the state predicted where its command takes effect.

    Used for the laws without a lumped-error observer: law (5)/(6) as printed and the DSMC laws
    (the discrete TVSL predicts inside, with its observer: tvsl_discrete.py). The wrapped law
    sees time t + d T and the predicted state; the output's q_d, dq_d are the reference at the
    measured time t (what is tracked at the state answered), its s, c, gain the law's at t + d T.

    A TVSL law's lines start where its first command takes effect, t0 + d T: before that the
    arm cannot follow them. A tracking law keeps the reference's time base t0.

    Parameters
    ----------
    law : TvslLaw or DsmcLaw
    delay : int
        d [periods].
    substeps : int
        RK4 steps per period of the prediction.
    """

    def __init__(self, law, delay: int, substeps: int = 1):
        self.law = law
        self.delay = check_delay(delay)
        self.T = law.T
        self.n = law.n
        self.model = law.model
        self.reference = law.reference
        self.in_flight = InFlight(self.delay)
        self._predictor = Predictor(law.model, law.data, self.T, substeps)
        self._lines = hasattr(law, 'designs')  # a TVSL law: its lines start at t0 + d T
        self.t0 = None

    def __getattr__(self, name):  # designs, saturate, ...: the wrapped law's
        return getattr(self.__dict__['law'], name)

    def start(self, t0: float, q, dq):
        """Begin a motion at the measured state (q, dq) of time t0 [s]."""
        self.t0 = float(t0)
        ahead = self.delay * self.T
        q1, dq1 = self._predictor.predict(np.asarray(q, dtype=float),
                                          np.asarray(dq, dtype=float), self.in_flight.commands())
        if self._lines:
            return self.law.start(self.t0 + ahead, q1, dq1)
        return self.law.start(self.t0, q1, dq1, first_step=ahead)

    def resume(self, old: 'DelayCompensated') -> None:
        """Carry on `old`'s motion and its commands in flight with this law's gains."""
        self.t0 = old.t0
        self.in_flight = old.in_flight
        self.law.resume(old.law)

    def continue_loop(self, old, shift: float) -> None:
        """A new motion of the same loop: the commands `old` sent are still in flight."""
        if isinstance(old, DelayCompensated) and old.delay == self.delay:
            self.in_flight = old.in_flight

    def reset_observer(self) -> None:
        """After a gap: what was held is unknown, predict as if nothing were."""
        self.in_flight.clear()
        reset = getattr(self.law, 'reset_observer', None)
        if reset is not None:
            reset()

    def step(self, t: float, q, dq, applied=None):
        """The wrapped law's answer to the state predicted at t + d T (`applied` unused)."""
        if self.t0 is None:
            self.start(t, q, dq)
        q1, dq1 = self._predictor.predict(np.asarray(q, dtype=float),
                                          np.asarray(dq, dtype=float), self.in_flight.commands())
        o = self.law.step(t + self.delay * self.T, q1, dq1)
        self.in_flight.sent(o.u)
        q_d, dq_d, _ = self.reference(t - self.t0)
        return control_output(o.u, o.s, o.c, o.gain, np.asarray(q_d, dtype=float),
                              np.asarray(dq_d, dtype=float), o.saturated)
