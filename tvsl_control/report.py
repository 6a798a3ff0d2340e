"""From a bag (or an in-process run) to the numbers of the report: ITAE, peaks, verdicts.

A `Run` is the common shape of a closed-loop record; `run_from_bag` builds it from the topics
smc_controller and arm_sim publish, `run_from_sim` from a `SimResult`, so the report, the demo
table and the plots work on either.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .core import design as dz
from .core.metrics import ACCELERATION_WINDOW, MotionMetrics, evaluate, windowed_acceleration


class ReportError(ValueError):
    """A bag that does not hold what the report needs; the message says what is missing."""


@dataclass(frozen=True)
class Run:
    """One motion, sampled at the answered states; t = 0 is the motion start [s]."""

    names: tuple
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    u: np.ndarray          # torque applied over the step that starts at t [N m]
    s: np.ndarray
    c: np.ndarray
    gain: np.ndarray
    t0: float              # stamp of the motion start [s]

    def metrics(self, window: float = ACCELERATION_WINDOW) -> MotionMetrics:
        m = evaluate(self.t, self.q, self.dq, self.q_d, self.dq_d, self.u, window=window)
        return m

    def windowed_acceleration(self, window: float = ACCELERATION_WINDOW):
        return windowed_acceleration(self.t, self.dq - self.dq_d, window)


def run_from_sim(r, names=None) -> Run:
    n = r.q.shape[1]
    return Run(tuple(names or (f'joint{i + 1}' for i in range(n))), r.t - r.t[0], r.q, r.dq,
               r.q_d, r.dq_d, r.u, r.s, r.c, r.gain, float(r.t[0]))


def _match(stamps_ns: np.ndarray, wanted_ns: np.ndarray) -> np.ndarray:
    """Index into `stamps_ns` (sorted) of each wanted stamp; -1 where absent."""
    order = np.argsort(stamps_ns, kind='stable')
    sorted_ = stamps_ns[order]
    pos = np.clip(np.searchsorted(sorted_, wanted_ns), 0, max(sorted_.size - 1, 0))
    hit = sorted_.size > 0
    found = hit & (sorted_[pos] == wanted_ns) if sorted_.size else np.zeros(wanted_ns.size, bool)
    return np.where(found, order[pos], -1)


def run_from_bag(bag, *, states='joint_states', reference='smc_controller/reference',
                 sliding='smc_controller/sliding') -> Run:
    """Join the plant's states with what the controller tracked, by header stamp.

    The first answered state is the motion start (INTERFACE.md). The torque over the step
    from state k is the `effort` of state k+1 (arm_sim reports what it applied).
    """
    try:
        js = bag.joint_states(bag.topic(states))
        ref = bag.joint_states(bag.topic(reference))
    except (KeyError, ValueError) as exc:
        raise ReportError(f'bag lacks {states!r} or {reference!r} states: {exc}') from None
    if len(ref) == 0 or len(js) == 0:
        raise ReportError('bag holds no answered states (joint_states or reference empty)')
    names = tuple(ref.names)
    col = [list(js.names).index(nm) for nm in names] if set(names) <= set(js.names) else None
    if col is None:
        raise ReportError(f'reference joints {names} are not all in joint_states {js.names}')
    # one row per distinct answered stamp, in time order
    ref_ns, first = np.unique(ref.stamp_ns, return_index=True)
    k = _match(js.stamp_ns, ref_ns)
    ok = k >= 0
    if not np.any(ok):
        raise ReportError('no joint_states stamp matches a reference stamp')
    ref_rows, k = first[ok], k[ok]
    q, dq = js.position[k][:, col], js.velocity[k][:, col]
    nxt = _match(js.stamp_ns, np.append(js.stamp_ns[k][1:], -1))
    u = np.where((nxt >= 0)[:, None], js.effort[np.maximum(nxt, 0)][:, col], np.nan)
    if u.shape[0] > 1:
        u[-1] = u[-2]
    try:
        sl = bag.joint_states(bag.topic(sliding))
        j = _match(sl.stamp_ns, ref_ns[ok])
        pick = lambda a: np.where((j >= 0)[:, None], a[np.maximum(j, 0)], np.nan)
        s, c, gain = pick(sl.position), pick(sl.velocity), pick(sl.effort)
    except (KeyError, ValueError):
        s = c = gain = np.full(q.shape, np.nan)
    t_abs = ref_ns[ok] * 1e-9
    return Run(names, t_abs - t_abs[0], q, dq, ref.position[ref_rows], ref.velocity[ref_rows],
               u, s, c, gain, float(t_abs[0]))


@dataclass(frozen=True)
class Limits:
    """What the run is judged against (paper 000's constraints), per joint; inf = unchecked."""

    v_max: np.ndarray
    a_max: np.ndarray
    c_f: np.ndarray | None = None


def report(run: Run, limits: Limits | None = None, window: float = ACCELERATION_WINDOW) -> dict:
    """The JSON document of INTERFACE.md ("Reports") plus verdicts and, when c_f is known,
    the closed-form ITAE of eq. (12) over the same horizon."""
    m = run.metrics(window)
    n = len(run.names)
    joints = []
    e0 = run.q[0] - run.q_d[0]
    for i, name in enumerate(run.names):
        j = {'name': name, 'itae': float(m.itae[i]),
             'max_abs_velocity': float(m.max_abs_velocity[i]),
             'max_abs_acceleration': float(m.max_abs_acceleration[i]),
             'final_abs_error': float(m.final_abs_error[i]),
             'largest_rise': float(m.largest_rise[i]),
             'max_abs_torque': float(np.nanmax(np.abs(run.u[:, i]))),
             'chattering': float(np.nansum(np.abs(np.diff(run.u[:, i]))))}
        if limits is not None:
            v, a = float(limits.v_max[i]), float(limits.a_max[i])
            j.update(v_max=v, a_max=a,
                     velocity_ok=bool(m.max_abs_velocity[i] <= v * 1.01),
                     acceleration_ok=bool(m.max_abs_acceleration[i] <= a * 1.02),
                     monotone=bool(m.largest_rise[i] <= 1e-5))
            if limits.c_f is not None and abs(e0[i]) > 1e-12:
                d = dz.design_line(e0[i], v, a, float(limits.c_f[i]))
                j.update(A=d.A, t_f=d.t_f, branch=d.branch,
                         itae_closed_form=dz.itae(d.A, e0[i], d.c_f, horizon=m.duration))
        joints.append(j)
    return {'joints': joints, 't0': run.t0, 'duration': m.duration,
            'acceleration_window': window, 'samples': int(run.t.size),
            'tolerances': {'velocity': 0.01, 'acceleration': 0.02, 'rise': 1e-5}
            if limits is not None else None, 'n': n}


def format_table(doc: dict) -> str:
    """A plain-text table of `report`'s document."""
    has_cf = any('itae_closed_form' in j for j in doc['joints'])
    head = f'{"joint":<10}{"ITAE":>10}'
    if has_cf:
        head += f'{"eq.(12)":>10}{"ratio":>8}'
    head += f'{"max|de|":>10}{"max|dde|":>10}{"|e| end":>11}{"rise":>10}'
    if doc['joints'] and 'velocity_ok' in doc['joints'][0]:
        head += '  verdict (v, a, monotone)'
    lines = [head]
    for j in doc['joints']:
        row = f'{j["name"]:<10}{j["itae"]:>10.4f}'
        if has_cf:
            cf = j.get('itae_closed_form', math.nan)
            row += f'{cf:>10.4f}{j["itae"] / cf if cf else math.nan:>8.4f}'
        row += (f'{j["max_abs_velocity"]:>10.4f}{j["max_abs_acceleration"]:>10.4f}'
                f'{j["final_abs_error"]:>11.2e}{j["largest_rise"]:>10.2e}')
        if 'velocity_ok' in j:
            row += '  ' + ' '.join('ok' if j[k] else 'FAIL'
                                   for k in ('velocity_ok', 'acceleration_ok', 'monotone'))
        lines.append(row)
    lines.append(f'duration {doc["duration"]:.3f} s from t0 = {doc["t0"]:.3f} s, '
                 f'{doc["samples"]} samples; max|dde| = mean over {doc["acceleration_window"] * 1e3:g} ms')
    return '\n'.join(lines)
