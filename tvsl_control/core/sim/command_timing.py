"""When a command takes effect in the simulated plant, the step integrated in pieces, and the
measured delay from state publication to command effect (arm_sim's ``command_delay`` and
``command_timing``).

Time line. State k is sampled at t_k = k T. A command takes effect at t_m + tau (0 <= tau < T)
and is held until the next one takes effect (zero-order hold). Where it takes effect:

* lockstep: the answer to state k at t_{k+d} (d = ``command_delay``); steps k < d have no
  command in effect yet: brakes (the state does not move, the torque is 0).
* real time, physics on the wall clock: t_k is the instant state k was published (steady
  clock), and a command that arrives ``offset`` = (arrival - that instant) after the newest
  published state k takes effect, before the d whole periods of ``command_delay`` are added:

  ``arrival``      at t_k + offset; a command that arrives once the period is over
                   (offset >= T: arm_sim was late to publish state k+1) at t_{k+1}, the start of
                   the next one; one received while state k was being computed (offset < 0:
                   after the period k-1 was closed) at t_k;
  ``next_period``  at t_{k+1}, the next period boundary: ros2_control's read-update-write takes
                   the newest command at the update of cycle k+1 and writes it for [t_{k+1},
                   t_{k+2}];
  ``sample``       at t_k: the newest command received before the period is integrated is
                   held over all of it (the ideal loop, as if the simulation waited for it).

  then ``command_delay`` = d moves that instant d periods later: t_m + tau -> t_{m+d} + tau.
  Commands taking effect at the same instant: the newest wins (the others never act).

The measured delay of a command is (instant it takes effect) - t_j, where j is the newest
state published before the command arrived (a command carries no stamp: it is taken as the
answer to the newest state the controller could have seen). A step "missed its period" when no
command arrived within T after its state was published and before the next state was.
"""
from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from . import integrate

TIMINGS = ('arrival', 'next_period', 'sample')


class TimingError(ValueError):
    """An unknown command_timing or a negative command_delay."""


def effect_instant(timing: str, period: int, offset: float, T: float) -> tuple[int, float]:
    """Where a command received `offset` [s] after state `period` was published takes effect,
    before command_delay: ``(m, tau)`` for t_m + tau, 0 <= tau < T (module docstring)."""
    if timing == 'sample':
        return period, 0.0
    if timing == 'next_period':
        return period + 1, 0.0
    if timing != 'arrival':
        raise TimingError(f'command_timing = {timing!r} must be one of: {", ".join(TIMINGS)}')
    if offset >= T:
        return period + 1, 0.0
    return period, max(offset, 0.0)


@dataclass(frozen=True)
class Piece:
    """Part of a step: ``start`` and ``length`` [s] from t_k; ``u`` [N m | N] held, or None
    (brakes: no command in effect yet, the state does not move)."""

    start: float
    length: float
    u: np.ndarray | None


class CommandSchedule:
    """The commands in flight and the one held; ``take(k)`` gives the pieces of step k.

    Parameters
    ----------
    sample_time : float
        T [s].
    delay : int
        command_delay d [periods], >= 0: every command takes effect d periods later.
    """

    def __init__(self, sample_time: float, delay: int = 0):
        if int(delay) != delay or delay < 0:
            raise TimingError(f'command_delay = {delay!r} must be an integer >= 0')
        self.T = float(sample_time)
        self.delay = int(delay)
        self._pending: deque = deque()  # [m, tau, u, delay [s]] in the order they take effect
        self.held = None  # the command in effect at the end of the last step taken

    def add(self, period: int, tau: float, u, delay: float = 0.0) -> None:
        """`u` takes effect at t_{period + d} + tau; `delay` [s]: the measured delay before d."""
        m = period + self.delay
        entry = [m, tau, u, delay + self.delay * self.T]
        if self._pending:
            last = self._pending[-1]
            if (m, tau) <= (last[0], last[1]):  # same instant (or, never expected, earlier)
                entry[0], entry[1] = last[0], last[1]
                self._pending[-1] = entry  # the newest wins
                return
        self._pending.append(entry)

    def take(self, k: int) -> tuple[tuple[Piece, ...], list[float]]:
        """Pieces covering [t_k, t_k + T] and the delays [s] of the commands that took effect."""
        T = self.T
        pieces, delays = [], []
        start, u = 0.0, self.held
        pending = self._pending
        while pending and pending[0][0] <= k:
            m, tau, v, delay = pending.popleft()
            tau = tau if m == k else 0.0
            if tau > start:
                pieces.append(Piece(start, tau - start, u))
                start = tau
            u = v
            delays.append(delay)
        pieces.append(Piece(start, T - start, u))
        self.held = u
        return tuple(pieces), delays

    @property
    def in_flight(self) -> int:
        return len(self._pending)


def whole_step(u, T: float) -> tuple[Piece]:
    """One piece: `u` held over the whole step (None: brakes)."""
    return (Piece(0.0, T, u),)


def integrate_pieces(model, data, q, dq, pieces, t: float, T: float, disturbance=None,
                     substeps: int = 4, limits=None):
    """Integrate step [t, t + T] piece by piece; ``(q, dq, effort)``.

    A brake piece (``u`` None) leaves the state where it is; a piece of length h gets
    ceil(substeps h / T) RK4 sub-steps (at least 1); a single whole-step piece is exactly
    ``integrate.step(..., u, t, T, disturbance, substeps)``. ``effort`` [N m | N] is the
    time-weighted mean of the held torques after `limits` (brakes count 0).
    """
    n = len(q)
    if len(pieces) == 1 and pieces[0].length == T:
        u = pieces[0].u
        if u is None:
            return q, dq, np.zeros(n)
        u = u if limits is None else np.clip(u, -limits, limits)
        q, dq = integrate.step(model, data, q, dq, u, t, T, disturbance, substeps)
        return q, dq, np.asarray(u, dtype=float)
    effort = np.zeros(n)
    for p in pieces:
        if p.length <= 0.0 or p.u is None:
            continue
        u = p.u if limits is None else np.clip(p.u, -limits, limits)
        sub = max(1, math.ceil(substeps * p.length / T - 1e-9))
        q, dq = integrate.step(model, data, q, dq, u, t + p.start, p.length, disturbance, sub)
        effort += np.asarray(u, dtype=float) * (p.length / T)
    return q, dq, effort


@dataclass(frozen=True)
class DelayFigures:
    """Measured delay from state publication to command effect.

    ``commands``: commands that took effect; ``median``, ``p99`` [s] of their delay (nan when
    none; resolution T / 1000); ``steps``: steps counted (from the first command received on);
    ``missed``: those whose command did not arrive within T after their state was published.
    """

    commands: int
    median: float
    p99: float
    steps: int
    missed: int


class DelayStats:
    """Delays in a histogram of bounded size (a long run keeps constant memory).

    Bins of T / 1000 from d T to (d + 3) T (a delay under the attribution of the module
    docstring lies in [d T, (d + 2) T]), one overflow bin. Thread safe (arm_sim records from
    its stepping thread and reports from its executor).
    """

    BINS_PER_PERIOD = 1000
    PERIODS = 3

    def __init__(self, sample_time: float, delay: int = 0):
        self.T = float(sample_time)
        self.base = int(delay) * self.T
        self.width = self.T / self.BINS_PER_PERIOD
        self._nbins = self.BINS_PER_PERIOD * self.PERIODS
        # a list: += 1 on it is ~20x cheaper than on a numpy element (once per step)
        self._counts = [0] * (self._nbins + 1)
        self._steps = 0
        self._missed = 0
        self._lock = threading.Lock()

    def record(self, delays) -> None:
        """Delays [s] of commands that took effect."""
        if not delays:
            return
        base, width, top, counts = self.base, self.width, self._nbins, self._counts
        with self._lock:
            for x in delays:
                # + 1e-6 of a bin: d T + T / 1000 * i computed in floats lands in bin i
                i = int((x - base) / width + 1e-6)
                counts[min(max(i, 0), top)] += 1

    def step(self, on_time: bool) -> None:
        """One step counted; `on_time`: its command arrived within T of its state."""
        with self._lock:
            self._steps += 1
            if not on_time:
                self._missed += 1

    def snapshot(self):
        with self._lock:
            return np.array(self._counts, dtype=np.int64), self._steps, self._missed

    def figures(self, since=None) -> DelayFigures:
        """Over the whole run, or since an earlier :meth:`snapshot`."""
        counts, steps, missed = self.snapshot()
        if since is not None:
            counts, steps, missed = counts - since[0], steps - since[1], missed - since[2]
        total = int(counts.sum())
        if total == 0:
            return DelayFigures(0, math.nan, math.nan, steps, missed)
        cum = np.cumsum(counts)

        def rank(q):  # nearest rank; the overflow bin reads as +inf
            i = int(np.searchsorted(cum, math.ceil(q * total)))
            return math.inf if i >= self._nbins else self.base + i * self.width
        return DelayFigures(total, rank(0.5), rank(0.99), steps, missed)
