"""In-process closed loop: the plant integrated over T with the law's torque held (zero-order hold).

This is the same sampled loop as arm_sim + smc_controller in lockstep, without DDS: state k is
sampled at t_k = k T, the law answers with u_k, the plant integrates u_k over [t_k, t_k + T].
The plant is arm_sim's own object (core/sim/plant.py: brakes, held joints, end stops, divergence),
and the law sees the state as smc_controller shows it: its ``joints`` picked from the model's
by name, the joints outside them locked in its model where measured (core/dynamics/joint_view.py), a
continuous joint's angle moved by whole turns to within pi of its target.

With ``command_delay`` d the answer u_k is held over [t_k+d, t_k+d+1] instead (arm_sim's
``command_delay``); until the first answer takes effect the arm is held where it is (brakes).
d may also be one delay per answer (an array): answer j then takes effect at step j + d_j
(arm_sim's schedule, core/sim/command_timing.py: an answer that would take effect before an older
one still in flight takes its place, the newest wins), and a step at which none is new holds
the last one. ``command_timing`` (core/sim/timing_trace.py) says per step which answer is held and
which states the controller answers at all: stale runs, a drifting delay, bursts, stalls, drops.
The law is told, as arm_sim's ``joint_states.effort`` tells the controller, the torque held over
the step that ended at each state.
"""
from __future__ import annotations

import numpy as np

from .disturbance import Disturbance
from .plant import Plant, PlantDiverged
from .result import SimResult
from ..dynamics.joint_view import JointView, continuous_mask
from ..dynamics.urdf_arm import wrap_near

__all__ = ['SimResult', 'simulate', 'PlantDiverged']


def simulate(plant, law, *, sample_time: float, duration: float, q0, dq0=None,
             disturbance: Disturbance | None = None, substeps: int | None = None,
             effort_limits=None, command_delay=0, command_timing=None, commanded=None,
             applied_effort: bool = True) -> SimResult:
    """Run `law` against `plant` from (q0, dq0) for `duration` seconds.

    Parameters
    ----------
    plant : ArmModel
        The true arm (with its friction); stepped as core/sim/plant.py's `Plant`.
    law : TvslLaw or DsmcLaw
        Anything with ``start(t0, q, dq)`` and ``step(t, q, dq) -> ControlOutput``. Its model's
        joints (a `JointView`: a subset or another order) say what it is shown.
    sample_time : float
        T [s].
    duration : float
        Length of the run [s]; N = round(duration / T) + 1 samples.
    q0, dq0 : array_like
        Initial state of the model's joints [rad, rad/s]; dq0 defaults to rest.
    disturbance : Disturbance, optional
        d(t) added to the plant (eq. 1).
    substeps : int, optional
        Integrator sub-steps per period (integrate.step's default when None).
    effort_limits : array_like, optional
        The plant clips the held torque to +-limit (as arm_sim does); `u` records what was applied.
    command_delay : int or array_like of int
        d [periods]: answer k is held over [t_k+d, t_k+d+1]; or one delay per answer (length N).
        `u` records the torque held over each step (zeros while braked).
    command_timing : TimingTrace, optional
        Instead of `command_delay`: the answer held over each step and the states answered
        (core/sim/timing_trace.py; fitted to N steps). A state the controller does not answer is
        not shown to the law; its row of s, c, gain, q_d, dq_d repeats the last answer's.
    commanded : sequence of int, optional
        Model indices a command's data drives (arm_sim's ``joints``); the others are held
        where they start. Default: all, the model's order.
    applied_effort : bool
        Hand the law the torque the plant held over the last step (smc_controller's
        ``applied_effort: state``); False: None (``commands``).

    Raises
    ------
    PlantDiverged
        The state left the model's domain (a ValueError naming the joints).
    """
    T = float(sample_time)
    N = int(round(duration / T)) + 1
    arm = Plant(plant, T, q0, dq0, commanded=commanded, disturbance=disturbance,
                effort_limits=effort_limits, substeps=substeps)
    show = _Controller(law, arm)
    n = show.n
    out = {k: np.empty((N, n)) for k in ('q', 'dq', 'u', 's', 'c', 'gain', 'q_d', 'dq_d')}
    sat = np.zeros((N, n), dtype=bool)
    Q, DQ, U, S, C, GAIN, QD, DQD = (out[k] for k in ('q', 'dq', 'u', 's', 'c', 'gain', 'q_d',
                                                       'dq_d'))
    QM, DQM = (Q, DQ) if show.idx is None else (np.empty((N, arm.n)), np.empty((N, arm.n)))
    delays = np.broadcast_to(np.asarray(command_delay, dtype=int), (N,))
    if np.any(delays < 0):
        raise ValueError(f'command_delay must be >= 0, got {int(delays.min())}')
    delays = delays.tolist()
    trace = None if command_timing is None else command_timing.fit(N)
    lag = None if trace is None else trace.lag.tolist()
    answered = None if trace is None else trace.answered.tolist()
    answers = {}
    q, dq = show.state(arm, 0.0)
    law.start(0.0, q, dq)
    o = None
    for k in range(N):
        t = k * T
        if k:
            q, dq = show.state(arm, t)
        if trace is None or answered[k] or o is None:
            o = law.step(t, q, dq, show.pick(arm.effort) if applied_effort else None)
            if trace is not None:
                answers[k] = o.u
        Q[k], DQ[k] = q, dq
        if QM is not Q:
            QM[k], DQM[k] = arm.q, arm.dq
        S[k], C[k], GAIN[k] = o.s, o.c, o.gain
        QD[k], DQD[k], sat[k] = o.q_d, o.dq_d, o.saturated
        if trace is None:   # answer k takes effect at step k + d_k (brakes before the first)
            arm.command(o.u, period=k + delays[k])
        elif lag[k] >= 0:   # the trace: the answer to state k - lag takes effect now
            arm.command(answers[k - lag[k]])
        if k + 1 < N:
            arm.advance()
            U[k] = show.pick(arm.effort)
        else:
            U[k] = show.pick(arm.final_torque())
    ddq = np.empty((N, n))
    ddq[:-1] = np.diff(out['dq'], axis=0) / T
    ddq[-1] = ddq[-2] if N > 1 else 0.0
    return SimResult(t=np.arange(N) * T, ddq=ddq, saturated=sat, q_model=QM, dq_model=DQM,
                     stop_steps=arm.stop_steps.copy(), **out)


class _Controller:
    """The state as smc_controller shows it to its law (nodes/smc_controller.py ``_on_state``):
    the law model's joints picked by name from the plant's, the joints its `JointView` locks
    locked where measured, continuous joints' angles near the target (core/urdf_arm.wrap_near).
    """

    def __init__(self, law, plant: Plant):
        model = getattr(law, 'model', None)
        names = plant.names
        mine = tuple(names) if model is None else tuple(model.joint_names)
        missing = [j for j in mine if j not in names]
        if missing:
            raise ValueError(f'the law\'s joints {missing} are not joints of the plant '
                             f'{list(names)}')
        self.n = len(mine)
        self.idx = None if mine == names else np.array([names.index(j) for j in mine])
        if plant.n_cmd != self.n:
            raise ValueError(f'the law answers for {self.n} joints, the plant takes commands '
                             f'for {plant.n_cmd}')
        self.view = model if isinstance(model, JointView) else None
        self.locked = None
        if self.view is not None:
            self.locked = [(i, names.index(j)) for i, j in enumerate(self.view.locked_names)
                           if j in names]
        try:
            mask = continuous_mask(model)
        except AttributeError:  # a model without URDF joints (closed form)
            mask = np.zeros(self.n, dtype=bool)
        self.wrap = mask if np.any(mask) else None
        self.law = law

    def pick(self, x):
        return x if self.idx is None else x[self.idx]

    def state(self, plant: Plant, t: float):
        """(q, dq) of the law's joints at state k (locks the others in its model first)."""
        if self.locked:
            at = self.view.locked_positions
            for i, j in self.locked:
                at[i] = plant.q[j]
            if np.isfinite(at).all():
                self.view.lock(at)
        q, dq = self.pick(plant.q), self.pick(plant.dq)
        if self.wrap is not None:
            q = wrap_near(q, self.law.reference(t)[0], self.wrap)
        return q, dq
