"""arm_sim's command timing: the commands received, when each takes effect, what it reports.

The rules (``command_delay``, ``command_timing``, the measured delay) are those of
:mod:`tvsl_control.core.sim.command_timing`; this module holds the node's side of them:

* :meth:`PlantTiming.received` (the command callback) stamps each good command with its arrival
  on the steady clock (``time.monotonic``) into an inbox;
* lockstep: :meth:`PlantTiming.answer` schedules the answer to state k for t_{k+d};
* real time: :meth:`PlantTiming.collect` (the stepping thread, at the deadline of step k)
  drains the inbox and schedules every command by its offset from the instant state k was
  published; step k missed its period unless a command arrived less than T after its state
  was published and before state k+1 was (steps counted from the state the first command
  answered on; step k is counted at step k+1, the last step of a run is not);
* the plant (core/sim/plant.py) takes the pieces of step k from the same schedule;
  :meth:`PlantTiming.took` records the delays of the commands that took effect;
* :meth:`PlantTiming.status` is the ``/diagnostics`` status, :meth:`PlantTiming.summary` the
  clause of the exit summary; with ``TVSL_TIMING_FILE`` set, :meth:`PlantTiming.arrays` are
  saved with timing.Timing's arrays: per received command its arrival, the step and offset at
  which it took effect (-1: superseded before it did) and its data; per step the instant its
  state was published.
"""
from __future__ import annotations

import math
import time
from array import array
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ..core.sim.command_timing import CommandSchedule, DelayStats, effect_instant


def _ms(x: float) -> str:
    return 'n/a' if math.isnan(x) else ('> 3 T' if math.isinf(x) else f'{x * 1e3:.3f} ms')


class PlantTiming:
    """One per arm_sim (module docstring).

    Parameters
    ----------
    sample_time : float
        T [s].
    delay : int
        command_delay [periods].
    timing : str
        command_timing (real time): 'arrival', 'next_period' or 'sample'.
    lockstep : bool
    record : bool
        Keep per-command records for :meth:`arrays` (TVSL_TIMING_FILE).
    schedule : CommandSchedule, optional
        The plant's (core/sim/plant.py ``Plant.schedule``): the commands are added to it here and
        taken from it by the plant; default a new one.
    """

    def __init__(self, sample_time: float, delay: int, timing: str, lockstep: bool,
                 record: bool = False, schedule: CommandSchedule | None = None):
        self.T = float(sample_time)
        self.delay = int(delay)
        self.timing = 'lockstep' if lockstep else timing
        self.schedule = CommandSchedule(self.T, self.delay) if schedule is None else schedule
        if self.schedule.delay != self.delay:
            raise ValueError(f'the schedule delays by {self.schedule.delay} periods, '
                             f'command_delay is {self.delay}')
        self.stats = DelayStats(self.T, self.delay)
        self._inbox: deque = deque()  # (arrival [s, steady], u): callback -> stepping thread
        self._first = None  # the state the first command answered: steps counted from it
        self._on_time_prev, self._prev_start = False, math.nan  # step k-1, its state's instant
        self._published = (0, math.nan)  # (k, instant [s]) of the newest published state
        self._last_report = self.stats.snapshot()
        self._record = record
        if record:
            self._arrival_ns, self._period_ns = array('q'), array('q')
            self._effect_step, self._effect_offset = array('q'), array('d')
            self._data = array('d')

    # -------------------------------------------------------------- receiving
    def received(self, u) -> None:
        """A good command (callback thread), stamped with its arrival."""
        self._inbox.append((time.monotonic(), u))

    def published(self, k: int) -> None:
        """State k goes out now (called just before it is published)."""
        now = time.monotonic()
        self._published = (k, now)
        if self._record:
            self._period_ns.append(int(now * 1e9))

    # -------------------------------------------------------------- scheduling
    def answer(self, k: int, u) -> None:
        """Lockstep: `u` answers state k (taken in effect at t_{k+d})."""
        if self._first is None:
            self._first = k
        self.stats.step(True)
        if self._record:
            self._keep((time.monotonic(), u), k + self.delay, 0.0)
        self.schedule.add(k, 0.0, u)

    def collect(self, k: int) -> bool:
        """Real time, step k about to be integrated: schedule what arrived; True if a command
        arrived during it (a fresh one). Step k-1 is counted now: a command for it may arrive
        after it was integrated and before state k went out."""
        _, start = self._published
        T = self.T
        on_prev, on_now, fresh = self._on_time_prev, False, False
        while self._inbox:
            arrival, u = self._inbox.popleft()
            fresh = True
            offset = arrival - start
            if offset >= 0.0:
                answered = k
                on_now = on_now or offset < T
            else:  # received while state k was computed: the newest published was k - 1
                answered = k - 1
                on_prev = on_prev or arrival - self._prev_start < T
            if self._first is None:
                self._first = answered
            m, tau = effect_instant(self.timing, k, offset, T)
            self._keep((arrival, u), m + self.delay, tau)
            self.schedule.add(m, tau, u, (m - answered) * T + tau)
        if self._first is not None and k - 1 >= self._first:
            self.stats.step(on_prev)
        self._on_time_prev, self._prev_start = on_now, start
        return fresh

    def took(self, delays) -> None:
        """The delays [s] of the commands that took effect over a step (Plant.advance)."""
        self.stats.record(delays)

    # -------------------------------------------------------------- records (timing file)
    def _keep(self, entry, step: int, tau: float) -> None:
        if not self._record:
            return
        arrival, u = entry
        # the newest command for an instant wins: the one it replaces never took effect
        if len(self._effect_step) and self._effect_step[-1] == step and \
                self._effect_offset[-1] == tau:
            self._effect_step[-1] = -1
        self._arrival_ns.append(int(arrival * 1e9))
        self._effect_step.append(step)
        self._effect_offset.append(tau)
        self._data.extend(np.asarray(u, dtype=float).tolist())

    def arrays(self) -> dict:
        """Per-command and per-step records for the timing file (empty without `record`)."""
        if not self._record:
            return {}
        n = len(self._arrival_ns)
        return {'command_arrival_ns': np.frombuffer(self._arrival_ns, dtype=np.int64)
                if n else np.zeros(0, np.int64),
                'command_effect_step': np.array(self._effect_step, dtype=np.int64),
                'command_effect_offset': np.array(self._effect_offset, dtype=float),
                'command_data': np.array(self._data, dtype=float).reshape(n, -1)
                if n else np.zeros((0, 0)),
                'state_published_ns': np.array(self._period_ns, dtype=np.int64),
                'command_delay': self.delay, 'command_timing': self.timing}

    # -------------------------------------------------------------- reporting
    def summary(self) -> str:
        f = self.stats.figures()
        return (f'; command delay ({self.timing}, command_delay {self.delay}): median '
                f'{_ms(f.median)}, p99 {_ms(f.p99)} over {f.commands} commands, {f.missed} of '
                f'{f.steps} steps missed their period')

    def status(self, name: str, hardware_id: str) -> DiagnosticStatus:
        """OK, or WARN if a step missed its period since the previous status; the figures since
        then and over the run."""
        now = self.stats.snapshot()
        win = self.stats.figures(since=self._last_report)
        self._last_report = now
        run = self.stats.figures()
        if self._first is None:
            level, text = DiagnosticStatus.OK, 'waiting for the first command'
        elif win.missed:
            level, text = DiagnosticStatus.WARN, (f'since the last report {win.missed} of '
                                                  f'{win.steps} steps missed their period')
        else:
            level, text = DiagnosticStatus.OK, 'running'
        values = {'command_timing': self.timing, 'command_delay': self.delay,
                  'delay median [ms]': _ms(win.median).removesuffix(' ms'),
                  'delay p99 [ms]': _ms(win.p99).removesuffix(' ms'),
                  'commands applied': win.commands, 'steps': win.steps,
                  'missed steps': win.missed,
                  'run: delay median [ms]': _ms(run.median).removesuffix(' ms'),
                  'run: delay p99 [ms]': _ms(run.p99).removesuffix(' ms'),
                  'run: commands applied': run.commands, 'run: steps': run.steps,
                  'run: missed steps': run.missed,
                  'commands in flight': self.schedule.in_flight}
        st = DiagnosticStatus(level=level, name=f'{name}: command timing', message=text,
                              hardware_id=hardware_id)
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        return st
