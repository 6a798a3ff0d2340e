"""In-process closed loop: the plant integrated over T with the law's torque held (zero-order hold).

This is the same sampled loop as arm_sim + smc_controller in lockstep, without DDS: state k is
sampled at t_k = k T, the law answers with u_k, the plant integrates u_k over [t_k, t_k + T].

With ``command_delay`` d the answer u_k is held over [t_k+d, t_k+d+1] instead (arm_sim's
``command_delay``); until the first answer takes effect the arm is held where it is (brakes).
d may also be one delay per answer (an array): answer j then takes effect at step j + d_j
(arm_sim's schedule, core/command_timing.py: an answer that would take effect before an older
one still in flight takes its place, the newest wins), and a step at which none is new holds
the last one. ``command_timing`` (core/timing_trace.py) says per step which answer is held and
which states the controller answers at all: stale runs, a drifting delay, bursts, stalls, drops.
The law is told, as arm_sim's ``joint_states.effort`` tells the controller, the torque held over
the step that ended at each state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import integrate
from .command_timing import CommandSchedule, integrate_pieces
from .disturbance import Disturbance
from .metrics import MotionMetrics, evaluate


@dataclass(frozen=True)
class SimResult:
    """Sampled closed-loop run, arrays of shape (N,) or (N, n).

    t [s]; q, dq [rad, rad/s]; ddq = mean acceleration over the step that starts at t_k
    [rad/s^2]; u = torque held over that step [N m]; s, c, gain, q_d, dq_d as in
    `ControlOutput`; saturated (bool).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    u: np.ndarray
    s: np.ndarray
    c: np.ndarray
    gain: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    saturated: np.ndarray

    def metrics(self, **kwargs) -> MotionMetrics:
        return evaluate(self.t, self.q, self.dq, self.q_d, self.dq_d, self.u, **kwargs)


def simulate(plant, law, *, sample_time: float, duration: float, q0, dq0=None,
             disturbance: Disturbance | None = None, substeps: int | None = None,
             effort_limits=None, command_delay=0, command_timing=None) -> SimResult:
    """Run `law` against `plant` from (q0, dq0) for `duration` seconds.

    Parameters
    ----------
    plant : ArmModel
        The true arm (with its friction).
    law : TvslLaw or DsmcLaw
        Anything with ``start(t0, q, dq)`` and ``step(t, q, dq) -> ControlOutput``.
    sample_time : float
        T [s].
    duration : float
        Length of the run [s]; N = round(duration / T) + 1 samples.
    q0, dq0 : array_like
        Initial state [rad, rad/s]; dq0 defaults to rest.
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
        (core/timing_trace.py; fitted to N steps). A state the controller does not answer is
        not shown to the law; its row of s, c, gain, q_d, dq_d repeats the last answer's.
    """
    T = float(sample_time)
    N = int(round(duration / T)) + 1
    n = plant.n
    q = np.array(q0, dtype=float)
    dq = np.zeros(n) if dq0 is None else np.array(dq0, dtype=float)
    data = plant.create_data()
    out = {k: np.empty((N, n)) for k in ('q', 'dq', 'u', 's', 'c', 'gain', 'q_d', 'dq_d')}
    sat = np.zeros((N, n), dtype=bool)
    lim = None if effort_limits is None or not np.any(np.isfinite(effort_limits)) else \
        np.asarray(effort_limits, dtype=float)
    # the per-step work is a few us: local names for the arrays, and the plant's Integrator
    # called directly (what integrate.step does after its per-call cache look-up)
    Q, DQ, U, S, C, GAIN, QD, DQD = (out[k] for k in ('q', 'dq', 'u', 's', 'c', 'gain', 'q_d',
                                                       'dq_d'))
    advance = integrate.Integrator(plant, data)._advance
    delays = np.broadcast_to(np.asarray(command_delay, dtype=int), (N,))
    if np.any(delays < 0):
        raise ValueError(f'command_delay must be >= 0, got {int(delays.min())}')
    law.start(0.0, q, dq)
    if command_timing is not None:
        _traced(plant, law, data, advance, command_timing.fit(N), T, N, q, dq, disturbance,
                substeps, lim, out, sat)
    elif not delays.any():  # the ideal loop: answer k held over [t_k, t_k+1]
        applied = None
        for k in range(N):
            t = k * T
            o = law.step(t, q, dq, applied)
            u = o.u if lim is None else np.clip(o.u, -lim, lim)
            Q[k], DQ[k] = q, dq
            U[k], S[k], C[k], GAIN[k] = u, o.s, o.c, o.gain
            QD[k], DQD[k], sat[k] = o.q_d, o.dq_d, o.saturated
            if k + 1 < N:
                q, dq = advance(data, q, dq, u, t, T, disturbance, substeps, None)
            applied = u
    else:  # arm_sim's own schedule: answer k takes effect at step k + d_k, brakes before
        schedule = CommandSchedule(T)
        applied = np.zeros(n)
        for k in range(N):
            t = k * T
            o = law.step(t, q, dq, applied)
            Q[k], DQ[k] = q, dq
            S[k], C[k], GAIN[k] = o.s, o.c, o.gain
            QD[k], DQD[k], sat[k] = o.q_d, o.dq_d, o.saturated
            schedule.add(k + int(delays[k]), 0.0, o.u)
            pieces, _ = schedule.take(k)
            if k + 1 < N:
                q, dq, applied = integrate_pieces(plant, data, q, dq, pieces, t, T,
                                                  disturbance, substeps, lim)
            else:
                held = pieces[-1].u
                applied = np.zeros(n) if held is None else (
                    held if lim is None else np.clip(held, -lim, lim))
            U[k] = applied
    ddq = np.empty((N, n))
    ddq[:-1] = np.diff(out['dq'], axis=0) / T
    ddq[-1] = ddq[-2] if N > 1 else 0.0
    return SimResult(t=np.arange(N) * T, ddq=ddq, saturated=sat, **out)


def _traced(plant, law, data, advance, trace, T, N, q, dq, disturbance, substeps, lim, out, sat):
    """simulate's loop under a timing trace: answer j is held from the step the trace says."""
    n = plant.n
    answers = {}
    held, o = None, None
    applied = np.zeros(n)
    lag, answered = trace.lag.tolist(), trace.answered.tolist()
    Q, DQ, U, S, C, GAIN, QD, DQD = (out[k] for k in ('q', 'dq', 'u', 's', 'c', 'gain', 'q_d',
                                                       'dq_d'))
    for k in range(N):
        t = k * T
        if answered[k] or o is None:
            o = law.step(t, q, dq, applied)
            answers[k] = o.u
        Q[k], DQ[k] = q, dq
        S[k], C[k], GAIN[k] = o.s, o.c, o.gain
        QD[k], DQD[k], sat[k] = o.q_d, o.dq_d, o.saturated
        if lag[k] >= 0:
            held = answers[k - lag[k]]
        applied = np.zeros(n) if held is None else (held if lim is None else
                                                    np.clip(held, -lim, lim))
        U[k] = applied
        if k + 1 < N and held is not None:
            q, dq = advance(data, q, dq, applied, t, T, disturbance, substeps, None)
