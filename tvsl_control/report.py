"""From a bag (or an in-process run) to the numbers of the report: ITAE, peaks, verdicts.

A `Run` is the common shape of a closed-loop record; `run_from_bag` builds it from the topics
smc_controller and arm_sim publish, `run_from_sim` from a `SimResult`, so the report, the demo
table and the plots work on either.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .bag.errors import BagError
from .bag.reader import WINDOW_MESSAGES, iter_windows, read_bag
from .core import design as dz
from .core.metrics import (ACCELERATION_WINDOW, MetricsAccumulator, MotionMetrics, evaluate,
                           windowed_acceleration)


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
class Summary:
    """What the report needs of a run: its joints, metrics, first error [rad], sample count
    and motion start [s]. `summarize` takes it from a `Run`; `summarize_bag` from a bag of
    any size, streaming."""

    names: tuple
    metrics: MotionMetrics
    e0: np.ndarray
    samples: int
    t0: float


def summarize(run: Run, window: float = ACCELERATION_WINDOW) -> Summary:
    return Summary(run.names, run.metrics(window), run.q[0] - run.q_d[0], int(run.t.size),
                   run.t0)


class _NotStreamable(Exception):
    """The bag breaks an assumption of the streaming join; `run_from_bag` decides instead."""


def _matches(bag, name: str) -> list:
    """The topics of `bag` that `Bag.topic(name)` could mean (exact, '/'+name, suffix)."""
    bare = name.lstrip('/')
    return [t for t in bag.topics if t in (name, '/' + bare) or t.endswith('/' + bare)]


class _StreamJoin:
    """`run_from_bag`'s join (states and reference by header stamp, the torque of a row from
    the next answered state) over a bag read window by window, feeding the rows to a
    `MetricsAccumulator` as they become final.

    A stamp is final once both topics have passed it: each topic's stamps must not decrease
    (in log order), which is how arm_sim and smc_controller publish; a bag that breaks this
    (two runs in one bag, say) raises _NotStreamable and is read whole instead. The sliding
    topic is not read: the report's numbers do not use it.
    """

    def __init__(self, window: float, states: str, reference: str):
        self.names = {'js': states, 'ref': reference}
        self.topics: dict = {}            # key -> full topic name, as first resolved
        self.joints: dict = {}            # key -> joint names
        self.pending: dict = {}           # key -> (stamp_ns, position, velocity, effort)
        self.last_stamp: dict = {}
        self.last_log: dict = {}
        self.final = None                 # stamps below this are joined and emitted
        self.held = None                  # the latest row, waiting for its torque
        self.prev_u = None                # the torque of the row before it
        self.acc = MetricsAccumulator(window)
        self.first = None                 # (stamp_ns, e0) of the first row
        self.col = None

    def push(self, bag) -> None:
        for key, name in self.names.items():
            try:
                topic = bag.topic(name)
            except BagError:
                if _matches(bag, name):   # ambiguous here: run_from_bag decides (and says so)
                    raise _NotStreamable from None
                continue                  # not in this window
            if self.topics.setdefault(key, topic) != topic:
                raise _NotStreamable
            try:
                js = bag.joint_states(topic)
            except BagError:
                raise _NotStreamable from None
            if self.joints.setdefault(key, js.names) != js.names:
                raise _NotStreamable
            st, lt = js.stamp_ns, js.log_time_ns
            low = max(self.last_stamp.get(key, st[0]), self.final if self.final is not None
                      else st[0])
            if (st[0] < low or np.any(st[1:] < st[:-1])
                    or lt[0] < self.last_log.get(key, lt[0])):
                raise _NotStreamable
            self.last_stamp[key], self.last_log[key] = int(st[-1]), int(lt[-1])
            new = (st, js.position, js.velocity, js.effort)
            old = self.pending.get(key)
            self.pending[key] = new if old is None else tuple(
                np.concatenate((a, b)) for a, b in zip(old, new))
        if len(self.last_stamp) == 2:
            self._emit(min(self.last_stamp.values()))

    def _take(self, key, limit):
        """The pending rows of `key` with stamp < limit (all if None), removed."""
        rows = self.pending[key]
        cut = len(rows[0]) if limit is None else int(np.searchsorted(rows[0], limit))
        self.pending[key] = tuple(a[cut:] for a in rows)
        return tuple(a[:cut] for a in rows)

    def _emit(self, limit) -> None:
        if self.col is None:
            names, have = self.joints['ref'], self.joints['js']
            if not set(names) <= set(have):
                raise _NotStreamable
            self.col = [list(have).index(nm) for nm in names]
        r_st, r_q, r_dq, _ = self._take('ref', limit)
        j_st, j_q, j_dq, j_u = self._take('js', limit)
        if limit is not None:
            self.final = limit
        if len(r_st) == 0:
            return
        first = np.ones(len(r_st), bool)          # one row per distinct stamp (sorted)
        first[1:] = r_st[1:] != r_st[:-1]
        k = np.searchsorted(j_st, r_st[first]) if len(j_st) else np.zeros(0, np.int64)
        k = np.minimum(k, max(len(j_st) - 1, 0))
        found = (j_st[k] == r_st[first]) if len(j_st) else np.zeros(0, bool)
        rows = np.flatnonzero(first)[found]
        k = k[found]
        if len(rows) == 0:
            return
        c = self.col
        part = (r_st[rows], j_q[k][:, c], j_dq[k][:, c], r_q[rows], r_dq[rows], j_u[k][:, c])
        if self.held is not None:
            part = tuple(np.concatenate((h, p)) for h, p in zip(self.held, part))
        if self.first is None:
            self.first = (int(part[0][0]), part[1][0] - part[3][0])
        # every row but the latest gets its torque from the next row's state
        self._add(part, u=part[5][1:], upto=len(part[0]) - 1)
        self.held = tuple(a[-1:] for a in part)

    def _add(self, part, u, upto) -> None:
        if upto <= 0:
            return
        t = part[0][:upto] * 1e-9 - self.first[0] * 1e-9
        self.acc.add(t, part[1][:upto] - part[3][:upto], part[2][:upto] - part[4][:upto], u)
        self.prev_u = u[-1:]

    def finish(self) -> Summary:
        if len(self.last_stamp) < 2:
            raise _NotStreamable           # a topic missing: let run_from_bag say which
        self._emit(None)
        if self.held is None:
            raise _NotStreamable
        # the last state has no successor: its torque is the row before's (run_from_bag)
        u = self.prev_u if self.prev_u is not None else np.full((1, len(self.col)), np.nan)
        self._add(self.held, u=u, upto=1)
        return Summary(tuple(self.joints['ref']), self.acc.result(),
                       self.first[1], self.acc.samples, self.first[0] * 1e-9)


def summarize_bag(path, window: float = ACCELERATION_WINDOW, *, states='joint_states',
                  reference='smc_controller/reference',
                  window_messages: int = WINDOW_MESSAGES) -> Summary:
    """`summarize(run_from_bag(read_bag(path)))` in memory that does not grow with the bag:
    the bag is read in windows of about `window_messages` messages and joined and evaluated
    as it goes (same numbers; sums up to their order of summation). A bag the streaming
    join cannot take (see _StreamJoin) is read whole; errors are run_from_bag's."""
    join = _StreamJoin(window, states, reference)
    try:
        for bag in iter_windows(path, window_messages=window_messages):
            join.push(bag)
        return join.finish()
    except _NotStreamable:
        pass
    with read_bag(path) as bag:
        return summarize(run_from_bag(bag, states=states, reference=reference), window)


@dataclass(frozen=True)
class Limits:
    """What the run is judged against (paper 000's constraints), per joint; inf = unchecked."""

    v_max: np.ndarray
    a_max: np.ndarray
    c_f: np.ndarray | None = None


def report(run: Run | Summary, limits: Limits | None = None,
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
             'chattering': float(m.chattering[i])}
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
    return {'joints': joints, 't0': summary.t0, 'duration': m.duration,
            'acceleration_window': window, 'samples': summary.samples,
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
