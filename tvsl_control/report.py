"""From a bag (or an in-process run) to the numbers of the report: ITAE, peaks, verdicts.

A run is core/sim/result.py's `SimResult`, the one result type of a motion: `runs_from_bag`
builds one per motion of a bag (through the one join, tvsl_control.join), `run_from_sim` shifts
a simulated one to its motion start, so the report, the demo table and the plots work on
either. `summarize_bag` gives each motion's
numbers in bounded memory.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .bag.reader import WINDOW_MESSAGES
from .core.design import tvsl_lines
from .core.design.moving_start import design_through
from .core.sim.result import SimResult
from .core.sim.metrics import ACCELERATION_WINDOW, MetricsAccumulator, MotionMetrics
from .join import REFERENCE, SLIDING, STATES, MotionStart, ReportError, Rows, join_bag

__all__ = ['Summary', 'Limits', 'ReportError', 'run_from_sim', 'runs_from_bag',
           'summarize', 'summarize_bag', 'report', 'report_motions', 'format_table',
           'format_motions']


def run_from_sim(r, names=None) -> SimResult:
    """`r` from its motion start (t = 0 there, t0 its time), its joints named."""
    n = r.q.shape[1]
    return replace(r, t=r.t - r.t[0], t0=float(r.t[0]),
                   names=tuple(names or r.names or (f'joint{i + 1}' for i in range(n))))


class _Runs:
    """Join consumer: each motion as a whole-array `SimResult` (for short bags and tests)."""

    def __init__(self):
        self.runs: list[SimResult] = []

    def start(self, m: MotionStart, names) -> None:
        self._m, self._names, self._parts = m, names, []

    def add(self, rows: Rows) -> None:
        self._parts.append(rows)

    def end(self) -> None:
        cat = {f: np.concatenate([getattr(p, f) for p in self._parts])
               for f in ('stamp_ns', 'q', 'dq', 'q_d', 'dq_d', 'u', 's', 'c', 'gain')}
        start = self._m.start_ns
        t = cat['stamp_ns'] * 1e-9 - start * 1e-9
        self.runs.append(SimResult(t=t, q=cat['q'], dq=cat['dq'], u=cat['u'], s=cat['s'],
                                   c=cat['c'], gain=cat['gain'], q_d=cat['q_d'],
                                   dq_d=cat['dq_d'], names=tuple(self._names),
                                   t0=start * 1e-9))


def runs_from_bag(path, *, states=STATES, reference=REFERENCE, sliding=SLIDING,
                  window_messages: int = WINDOW_MESSAGES) -> list:
    """Every motion of the bag at `path` as a `SimResult` (the join of tvsl_control.join; memory
    grows with the bag: for the figures of a long bag see plots' bounded path)."""
    return join_bag(path, _Runs(), states=states, reference=reference, sliding=sliding,
                    window_messages=window_messages).runs


@dataclass(frozen=True)
class Summary:
    """What the report needs of a run: its joints, metrics, first error [rad], sample count
    and motion start [s]. `summarize` takes it from a `SimResult`; `summarize_bag` from a bag of
    any size, streaming."""

    names: tuple
    metrics: MotionMetrics
    e0: np.ndarray
    samples: int
    t0: float
    index: int = 0            # the motion's place in the bag (0-based)
    cause: str = 'first'      # why it starts (tvsl_control.join.MotionStart)
    de0: np.ndarray | None = None  # de(0) [rad/s]: a motion started while moving
    tracking: bool = False    # the reference moves (dq_d != 0 somewhere): a trajectory, a sinusoid


def summarize(run: SimResult, window: float = ACCELERATION_WINDOW) -> Summary:
    return Summary(run.names, run.metrics(window), run.q[0] - run.q_d[0], int(run.t.size),
                   run.t0, de0=run.dq[0] - run.dq_d[0], tracking=bool(np.any(run.dq_d != 0.0)))


class _Summaries:
    """Join consumer: each motion's metrics, accumulated as its rows arrive."""

    def __init__(self, window: float):
        self.window = window
        self.out: list[Summary] = []

    def start(self, m: MotionStart, names) -> None:
        self._m, self._names = m, tuple(names)
        self._acc = MetricsAccumulator(self.window)
        self._e0 = self._de0 = None
        self._tracking = False

    def add(self, rows: Rows) -> None:
        if self._e0 is None:
            self._e0 = rows.q[0] - rows.q_d[0]
            self._de0 = rows.dq[0] - rows.dq_d[0]
        self._tracking = self._tracking or bool(np.any(rows.dq_d != 0.0))
        t = rows.stamp_ns * 1e-9 - self._m.start_ns * 1e-9
        self._acc.add(t, rows.q - rows.q_d, rows.dq - rows.dq_d, rows.u)

    def end(self) -> None:
        m = self._m
        self.out.append(Summary(self._names, self._acc.result(m.start_ns * 1e-9), self._e0,
                                self._acc.samples, m.start_ns * 1e-9, m.index, m.cause,
                                self._de0, self._tracking))


def summarize_bag(path, window: float = ACCELERATION_WINDOW, *, states=STATES,
                  reference=REFERENCE, window_messages: int = WINDOW_MESSAGES) -> list:
    """One `Summary` per motion of the bag at `path`, streamed: memory holds one window of
    the reader, the rows the join has not made final (tvsl_control.join: about LAG_NS of log
    time) and one accumulator (a `window` of samples) at a time, plus a few numbers per
    motion. The same numbers as `summarize` on each motion's `SimResult` (sums up to their order of
    summation)."""
    return join_bag(path, _Summaries(window), states=states, reference=reference,
                    window_messages=window_messages).out


@dataclass(frozen=True)
class Limits:
    """What the run is judged against (paper 000's constraints), per joint; inf = unchecked."""

    v_max: np.ndarray
    a_max: np.ndarray
    c_f: np.ndarray | None = None


def report(run: SimResult | Summary, limits: Limits | None = None,
           window: float = ACCELERATION_WINDOW) -> dict:
    """The JSON document of INTERFACE.md ("Reports") plus verdicts and, when c_f is known,
    the closed-form ITAE of eq. (12) over the same horizon. A `Summary` carries its own
    acceleration window (`window` is then not used)."""
    summary = run if isinstance(run, Summary) else summarize(run, window)
    m, e0 = summary.metrics, summary.e0
    window = m.window
    n = len(summary.names)
    joints = []
    for i, name in enumerate(summary.names):
        j = {'name': name, 'itae': float(m.itae[i]),
             'max_abs_velocity': float(m.max_abs_velocity[i]),
             'max_abs_acceleration': float(m.max_abs_acceleration[i]),
             'final_abs_error': float(m.final_abs_error[i]),
             'largest_rise': float(m.largest_rise[i]),
             'max_abs_torque': float(m.max_abs_torque[i]),
             'chattering': float(m.chattering[i]),
             # tracking (a trajectory's or sinusoid's motion): over the motion's samples
             'rms_error': float(m.rms_error[i]), 'max_abs_error': float(m.max_abs_error[i])}
        if limits is not None:
            v, a = float(limits.v_max[i]), float(limits.a_max[i])
            j.update(v_max=v, a_max=a,
                     velocity_ok=bool(m.max_abs_velocity[i] <= v * 1.01),
                     acceleration_ok=bool(m.max_abs_acceleration[i] <= a * 1.02),
                     monotone=bool(m.largest_rise[i] <= 1e-5))
            if limits.c_f is not None and abs(e0[i]) > 1e-12:
                # the controller's design: the section-3 motion through (e(0), de(0)), joined
                # at its t_s (at rest: paper 000's, t_s = 0; core/design/moving_start.py)
                de = 0.0 if summary.de0 is None else float(summary.de0[i])
                d, t_s = design_through(float(e0[i]), de, v, a, float(limits.c_f[i]))
                j.update(A=d.A, t_f=d.t_f, branch=d.branch, t_s=t_s,
                         itae_closed_form=tvsl_lines.itae_joined(d.A, d.e0, d.c_f, t_s,
                                                         horizon=m.duration))
        joints.append(j)
    for j, e in zip(joints, e0):
        j['e0'] = float(e)
    return {'joints': joints, 't0': summary.t0, 'duration': m.duration,
            'acceleration_window': window, 'samples': summary.samples,
            'tolerances': {'velocity': 0.01, 'acceleration': 0.02, 'rise': 1e-5}
            if limits is not None else None, 'n': n,
            'start': summary.t0, 'motion': summary.index + 1, 'cause': summary.cause,
            'tracking': summary.tracking}


def report_motions(summaries: list, limits: Limits | None = None) -> dict:
    """`report` of one motion, or ``{"motions": [report of each, ...]}`` for several
    (INTERFACE.md, "Reports"): each holds the single-motion keys and ``"start"``, the stamp of
    its t = 0 state [s], ``"motion"`` (1-based) and ``"cause"`` ('first', 'motion topic',
    'restart', 'new reference')."""
    docs = [report(s, limits) for s in summaries]
    return docs[0] if len(docs) == 1 else {'motions': docs}


def format_table(doc: dict) -> str:
    """A plain-text table of `report`'s document; a tracking motion's (its ``tracking``: the
    reference moves) adds the rms and peak of |e| over the motion."""
    has_cf = any('itae_closed_form' in j for j in doc['joints'])
    tracking = bool(doc.get('tracking'))
    # the name column fits the longest name (URDF names run long: l_gripper_l_finger_joint)
    w = max([10] + [len(j['name']) + 2 for j in doc['joints']])
    head = f'{"joint":<{w}}{"ITAE":>10}'
    if has_cf:
        head += f'{"eq.(12)":>10}{"ratio":>8}'
    head += f'{"max|de|":>10}{"max|dde|":>10}{"|e| end":>11}{"rise":>10}'
    if tracking:
        head += f'{"rms|e|":>11}{"max|e|":>11}'
    if doc['joints'] and 'velocity_ok' in doc['joints'][0]:
        head += '  verdict (v, a, monotone)'
    lines = [head]
    for j in doc['joints']:
        row = f'{j["name"]:<{w}}{j["itae"]:>10.4f}'
        if has_cf:
            cf = j.get('itae_closed_form', math.nan)
            row += f'{cf:>10.4f}{j["itae"] / cf if cf else math.nan:>8.4f}'
        row += (f'{j["max_abs_velocity"]:>10.4f}{j["max_abs_acceleration"]:>10.4f}'
                f'{j["final_abs_error"]:>11.2e}{j["largest_rise"]:>10.2e}')
        if tracking:
            row += f'{j["rms_error"]:>11.3e}{j["max_abs_error"]:>11.3e}'
        if 'velocity_ok' in j:
            row += '  ' + ' '.join('ok' if j[k] else 'FAIL'
                                   for k in ('velocity_ok', 'acceleration_ok', 'monotone'))
        lines.append(row)
    lines.append(f'duration {doc["duration"]:.3f} s from t0 = {doc["t0"]:.3f} s, '
                 f'{doc["samples"]} samples; max|dde| = mean over {doc["acceleration_window"] * 1e3:g} ms')
    return '\n'.join(lines)


_CAUSE = {'first': 'the first answered state', 'motion topic': 'smc_controller/motion',
          'restart': 'stamps went back: a restarted plant',
          'new reference': 'the reference jumped: a new target'}


def format_motions(doc: dict, total: int | None = None) -> str:
    """`format_table` per motion of `report_motions`' document, each headed by its start,
    e(0) and, where c_f is known, the design (A, t_f, branch; t_s of a start while moving) of
    each joint; `total`: the bag's motion count (default: the document's)."""
    docs = doc['motions'] if 'motions' in doc else [doc]
    out = []
    for d in docs:
        head = (f'motion {d["motion"]} of {total or len(docs)}: start at stamp {d["start"]:.6f} s '
                f'({_CAUSE.get(d["cause"], d["cause"])}), e(0) = '
                + ', '.join(f'{j["e0"]:.6g}' for j in d['joints']))
        design = [f'{j["name"]}: A = {j["A"]:.6g} 1/s^2, t_f = {j["t_f"]:.6g} s ({j["branch"]})'
                  + (f', joined at t_s = {j["t_s"]:.6g} s (moving start)' if j.get('t_s') else '')
                  for j in d['joints'] if 'A' in j]
        out.append('\n'.join([head] + (['design ' + '; '.join(design)] if design else [])
                             + [format_table(d)]))
    return '\n\n'.join(out)
