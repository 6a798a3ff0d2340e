"""The one join of a bag's topics into motions: states and reference by header stamp.

A bag is read window by window (``reader.iter_windows``; the whole bag is the case of one
window) and its answered states are handed to a consumer motion by motion, in pieces, as they
become final. The report, the whole-array `SimResult` runs and the bounded plots are consumers of it.

Rows. A row is a distinct stamp of the reference (``smc_controller/reference``, what the
controller answered) joined with the state of the same stamp (``joint_states``); the torque of a
row is the ``effort`` of the next row's state (arm_sim reports what it applied over the step
that ended there); the last row of a motion takes the torque of the row before it (it has no
successor in its motion). The sliding topic, when asked for, is joined the same way (NaN where
absent).

Motions. A motion starts at the first row, and then where

* the controller says so: a ``smc_controller/motion`` message (one per motion start, stamped
  with the motion's t = 0 state) whose stamp is a row's and whose log time is within
  `LAG_NS` of that row's;
* stamps go back (a restarted plant): in each topic's log order a stamp below the one before
  starts a new epoch; a reference epoch is joined with the states' epoch that began last at
  or before it (up to `PAIR_SLACK_NS` later, as a recorder may log the two topics in either
  order);
* for a bag without the motion topic (old bags, ``ros2 bag record`` of just the states and the
  reference) the reference jumps: q_d moves by more than its velocity dq_d explains (trapezoid
  over the stamp step) by more than `JUMP_TOL` [rad | m] on some joint -- a new target.

Memory. Besides one window of the reader, the join holds the rows that are not final yet: a
row is final once every joined topic has passed its stamp (each topic's stamps do not decrease
within an epoch) and the bag's log time has passed it by `LAG_NS` (so that its motion message,
if any, has been read). That is a bounded number of rows (LAG_NS of log time, a few thousand at
1 kHz) plus a few numbers per motion: it does not grow with the bag.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bag.errors import BagError
from .bag.reader import WINDOW_MESSAGES, iter_windows, names_topic

#: How much later than its row a motion message may be logged, and how long a row waits for
#: one [ns]: both are published by one node at one state, a recorder logs them within ms.
LAG_NS = 2_000_000_000
#: A restarted plant's first state may be logged this much after the controller's answer [ns].
PAIR_SLACK_NS = 500_000_000
#: A change of q_d that dq_d does not explain by more than this is a new target [rad | m]. A
#: smooth reference at 1 kHz-100 Hz deviates from its trapezoid by ~dt^3 |q'''| / 12 (< 1e-7
#: for the package's sinusoids); a new set-point moves by far more.
JUMP_TOL = 1e-6

STATES = 'joint_states'
REFERENCE = 'smc_controller/reference'
SLIDING = 'smc_controller/sliding'
MOTION = 'smc_controller/motion'


class ReportError(ValueError):
    """A bag that does not hold what the report needs; the message says what is missing."""


@dataclass(frozen=True)
class MotionStart:
    """index (0-based, in bag order), the stamp of its t = 0 row [ns] and why it starts:
    'first', 'motion topic', 'restart' (stamps went back) or 'new reference'."""

    index: int
    start_ns: int
    cause: str


@dataclass(frozen=True)
class Rows:
    """Consecutive rows of one motion, in stamp order; arrays (m, n) in the reference's joint
    order [rad | m, rad/s | m/s, N m | N]; s, c, gain NaN unless the sliding topic is joined."""

    stamp_ns: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    u: np.ndarray
    s: np.ndarray
    c: np.ndarray
    gain: np.ndarray


class _Epoch:
    """The rows of one topic between two stamp decreases, not yet taken by the join."""

    def __init__(self, first_log: int):
        self.first_log = first_log
        self.cols = None          # (stamp, log, position, velocity, effort)
        self.last_stamp = None

    def append(self, cols) -> None:
        self.cols = cols if self.cols is None else tuple(
            np.concatenate((a, b)) for a, b in zip(self.cols, cols))
        self.last_stamp = int(cols[0][-1])

    def take(self, below) -> tuple:
        """The rows with stamp < below (all if None), removed (a prefix: stamps sorted)."""
        if self.cols is None:
            return None
        cut = len(self.cols[0]) if below is None else int(np.searchsorted(self.cols[0], below))
        out = tuple(a[:cut] for a in self.cols)
        self.cols = tuple(a[cut:] for a in self.cols)
        return out


class _Topic:
    def __init__(self, name: str):
        self.name = name
        self.full = None          # the bag's topic name, as first resolved
        self.joints = None        # joint names, as first seen
        self.epochs: list[_Epoch] = []

    def resolve(self, bag):
        """This window's topic name, or None if the window lacks it; ambiguity is an error."""
        found = [t for t in bag.topics if names_topic(self.name, t)]
        if not found:
            return None
        try:
            topic = bag.topic(self.name)
        except BagError:
            raise ReportError(f'no topic {self.name!r}: ambiguous in the bag '
                              f'({", ".join(found)}); name one') from None
        if self.full is None:
            self.full = topic
        elif topic != self.full:
            raise ReportError(f'no topic {self.name!r}: ambiguous in the bag '
                              f'({self.full}, {topic}); name one')
        return topic

    def push(self, bag) -> None:
        topic = self.resolve(bag)
        if topic is None:
            return
        try:
            js = bag.joint_states(topic)
        except BagError as exc:
            raise ReportError(str(exc)) from None
        if len(js) == 0:
            return
        if self.joints is None:
            self.joints = tuple(js.names)
        if tuple(js.names) == self.joints:
            pos, vel, eff = js.position, js.velocity, js.effort
        else:
            missing = [nm for nm in self.joints if nm not in js.names]
            if missing:
                raise ReportError(f'{topic}: joints {missing} no longer present at stamp '
                                  f'{js.stamp[0]:.6f} s')
            col = [list(js.names).index(nm) for nm in self.joints]
            pos, vel, eff = js.position[:, col], js.velocity[:, col], js.effort[:, col]
        st, lt = js.stamp_ns, js.log_time_ns
        cuts = (np.flatnonzero(st[1:] < st[:-1]) + 1).tolist()
        if not self.epochs or (self.epochs[-1].last_stamp is not None
                               and st[0] < self.epochs[-1].last_stamp):
            cuts = [0, *cuts]
        for lo, hi in zip([0, *cuts], [*cuts, len(st)]):
            if hi <= lo:
                continue
            if lo in cuts:
                self.epochs.append(_Epoch(int(lt[lo])))
            self.epochs[-1].append((st[lo:hi], lt[lo:hi], pos[lo:hi], vel[lo:hi], eff[lo:hi]))

    def pair(self, log_ns: int):
        """Index of the epoch that began last at or before log_ns (+ slack); None if none."""
        k = None
        for i, ep in enumerate(self.epochs):
            if ep.first_log <= log_ns + PAIR_SLACK_NS:
                k = i
        return k


class MotionJoin:
    """The join (see the module docstring), feeding `consumer`:
    ``consumer.start(MotionStart, names)``, ``consumer.add(Rows)``, ``consumer.end()``."""

    def __init__(self, consumer, *, states=STATES, reference=REFERENCE, sliding=None,
                 motion=MOTION):
        self.consumer = consumer
        self.ref = _Topic(reference)
        self.others = {'js': _Topic(states)}
        if sliding:
            self.others['sl'] = _Topic(sliding)
        self.motion = _Topic(motion)
        self.motion_seen = False
        self.marks = np.zeros((0, 2), np.int64)   # pending motion messages (stamp, log)
        self.max_log = None
        self.col = None
        self.epoch = 0                # the reference epoch being joined
        self.pairs: dict = {}         # reference epoch -> {key: epoch index of that topic}
        self.index = -1               # the current motion
        self.held = None              # its latest row (a 1-row tuple), waiting for its torque
        self.prev_u = None
        self.prev_ref = None          # (stamp, q_d, dq_d) of the last joined row
        self.restart = False          # the next joined row opens a new reference epoch

    # -------------------------------------------------- input
    def push(self, bag) -> None:
        self.ref.push(bag)
        for t in self.others.values():
            t.push(bag)
        topic = self.motion.resolve(bag)
        if topic is not None:
            self.motion_seen = True
            m = bag.joint_states(topic)
            self.marks = np.concatenate((self.marks, np.column_stack((m.stamp_ns,
                                                                      m.log_time_ns))))
        if bag.message_count:
            self.max_log = max(self.max_log or bag.end_ns, bag.end_ns)
        self._emit(final=False)

    def finish(self) -> None:
        if not self.ref.epochs or not self.others['js'].epochs:
            raise ReportError(f'bag lacks {self.others["js"].name!r} or {self.ref.name!r} '
                              'states')
        self._emit(final=True)
        if self.index < 0:
            raise ReportError('no joint_states stamp matches a reference stamp')
        self._close()

    # -------------------------------------------------- the join
    def _pairs(self, k: int, final: bool):
        if k not in self.pairs:
            first = self.ref.epochs[k].first_log
            if not final and self.max_log < first + PAIR_SLACK_NS:
                return None       # a state epoch that starts a little later may still come
            self.pairs[k] = {key: t.pair(first) for key, t in self.others.items()}
        return self.pairs[k]

    def _emit(self, final: bool) -> None:
        if not self.ref.epochs or not self.others['js'].epochs:
            return
        while self.epoch < len(self.ref.epochs):
            k = self.epoch
            ep = self.ref.epochs[k]
            pairs = self._pairs(k, final)
            if pairs is None:
                return
            closed = k + 1 < len(self.ref.epochs)
            below = None
            if not final:
                lim = []
                if not closed:
                    lim.append(ep.last_stamp)
                for key, i in pairs.items():
                    t = self.others[key]
                    if i is not None and i == len(t.epochs) - 1:
                        lim.append(t.epochs[i].last_stamp)
                if ep.cols is not None and len(ep.cols[1]):
                    waiting = int(np.searchsorted(ep.cols[1], self.max_log - LAG_NS))
                    if waiting < len(ep.cols[1]):
                        lim.append(int(ep.cols[0][waiting]))
                below = min(lim) if lim else None
            ref = ep.take(below)
            other = {key: (self.others[key].epochs[i].take(below) if i is not None else None)
                     for key, i in pairs.items()}
            if ref is not None and len(ref[0]):
                self._join(ref, other)
            if final or (closed and len(ep.cols[0]) == 0):
                self.epoch += 1
                self.restart = True
                continue
            return

    def _join(self, ref, other) -> None:
        js = other['js']
        if js is None or len(js[0]) == 0:
            return
        if self.col is None:
            names, have = self.ref.joints, self.others['js'].joints
            if not set(names) <= set(have):
                raise ReportError(f'reference joints {names} are not all in joint_states '
                                  f'{have}')
            self.col = [list(have).index(nm) for nm in names]
        r_st = ref[0]
        first = np.ones(len(r_st), bool)          # one row per distinct stamp (sorted)
        first[1:] = r_st[1:] != r_st[:-1]
        rows = np.flatnonzero(first)
        k, found = _find(js[0], r_st[rows])
        rows, k = rows[found], k[found]
        if len(rows) == 0:
            return
        c = self.col
        n = len(c)
        sl = other.get('sl')
        if sl is not None and len(sl[0]):
            j, hit = _find(sl[0], r_st[rows])
            pick = lambda a: np.where(hit[:, None], a[j], np.nan)  # noqa: E731
            s, cc, g = pick(sl[2]), pick(sl[3]), pick(sl[4])
        else:
            s = cc = g = np.full((len(rows), n), np.nan)
        part = (r_st[rows], js[2][k][:, c], js[3][k][:, c], ref[2][rows], ref[3][rows],
                js[4][k][:, c], s, cc, g)
        self._segment(part, ref[1][rows])

    # -------------------------------------------------- motions
    def _starts(self, part, log) -> list:
        """(row, cause) of the motion starts among the joined rows `part`."""
        st = part[0]
        starts = []
        if self.index < 0 or self.restart:
            starts.append((0, 'first' if self.index < 0 else 'restart'))
            self.restart = False
        if len(self.marks):
            pos = np.searchsorted(st, self.marks[:, 0])
            pos_c = np.minimum(pos, len(st) - 1)
            hit = (st[pos_c] == self.marks[:, 0]) & (np.abs(log[pos_c] - self.marks[:, 1])
                                                     <= LAG_NS)
            for i in np.flatnonzero(hit).tolist():
                starts.append((int(pos_c[i]), 'motion topic'))
            stale = self.marks[:, 1] < (self.max_log or 0) - 3 * LAG_NS
            self.marks = self.marks[~hit & ~stale]
        elif not self.motion_seen:
            q_d, dq_d = part[3], part[4]
            if self.prev_ref is not None:
                st = np.concatenate(([self.prev_ref[0]], st))
                q_d = np.vstack((self.prev_ref[1], q_d))
                dq_d = np.vstack((self.prev_ref[2], dq_d))
            dt = np.diff(st)[:, None] * 1e-9
            off = np.abs(np.diff(q_d, axis=0) - 0.5 * (dq_d[1:] + dq_d[:-1]) * dt)
            jump = np.flatnonzero(np.any(off > JUMP_TOL, axis=1))
            shift = 0 if self.prev_ref is not None else 1
            starts += [(int(i) + shift, 'new reference') for i in jump.tolist()]
        self.prev_ref = (int(part[0][-1]), part[3][-1], part[4][-1])
        # one cause per row: the motion topic's over a jump; a restart's over both
        rank = {'first': 0, 'restart': 0, 'motion topic': 1, 'new reference': 2}
        best: dict = {}
        for row, cause in starts:
            if row not in best or rank[cause] < rank[best[row]]:
                best[row] = cause
        return sorted(best.items())

    def _segment(self, part, log) -> None:
        starts = self._starts(part, log)
        bounds = [r for r, _ in starts] + [len(part[0])]
        if not starts or starts[0][0] > 0:
            bounds = [0] + bounds
            starts = [(0, None)] + starts
        for (lo, cause), hi in zip(starts, bounds[1:]):
            piece = tuple(a[lo:hi] for a in part)
            if cause is not None:
                if self.index >= 0:
                    self._close()
                self.index += 1
                self.consumer.start(MotionStart(self.index, int(piece[0][0]), cause),
                                    tuple(self.ref.joints))
            self._add(piece)

    def _add(self, piece) -> None:
        if self.held is not None:
            piece = tuple(np.concatenate((h, p)) for h, p in zip(self.held, piece))
        m = len(piece[0]) - 1        # every row but the latest gets the next row's torque
        if m > 0:
            self._give(tuple(a[:m] for a in piece), piece[5][1:])
        self.held = tuple(a[-1:] for a in piece)

    def _give(self, rows, u) -> None:
        self.consumer.add(Rows(rows[0], rows[1], rows[2], rows[3], rows[4], u, *rows[6:]))
        self.prev_u = u[-1:]

    def _close(self) -> None:
        if self.held is not None:
            u = self.prev_u if self.prev_u is not None else np.full_like(self.held[1], np.nan)
            self._give(self.held, u)
        self.held = self.prev_u = None
        self.consumer.end()


def _find(sorted_stamps: np.ndarray, wanted: np.ndarray):
    """(index of the first row with each wanted stamp, found) in sorted stamps."""
    if len(sorted_stamps) == 0:
        return np.zeros(len(wanted), np.int64), np.zeros(len(wanted), bool)
    k = np.minimum(np.searchsorted(sorted_stamps, wanted), len(sorted_stamps) - 1)
    return k, sorted_stamps[k] == wanted


def join_bag(path, consumer, *, states=STATES, reference=REFERENCE, sliding=None,
             motion=MOTION, window_messages: int = WINDOW_MESSAGES):
    """Run the join over the bag at `path` into `consumer`; returns the consumer. Errors:
    ReportError (what the bag lacks), BagError (a bag that cannot be read). The bag is read
    for the joined topics only."""
    join = MotionJoin(consumer, states=states, reference=reference, sliding=sliding,
                      motion=motion)
    topics = [t for t in (states, reference, sliding, motion) if t]
    for bag in iter_windows(path, window_messages=window_messages, topics=topics):
        join.push(bag)
    join.finish()
    return consumer
