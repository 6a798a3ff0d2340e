r"""Timing faults of a real host as data: per step, which answer the plant holds and which states
the controller answers (``simulate(..., command_timing=trace)``).

A loaded host does more than delay each answer by a fixed number of periods: the controller
answers late, so the plant holds an old command for many periods (a *stale run*); it sees the
states in bursts or only the newest of several (the others are never answered: keep-last 1); it
stalls for tens of milliseconds; the real delay drifts by several periods from the declared one;
an answer is superseded before it takes effect (dropped, or merged with the next). All of these
are one trace of a run of N steps:

``lag[k]``       the answer held over step k, [t_k, t_k+1], counted back from k: the answer to
                 state k - lag[k] took effect at t_k (lag >= 0); -1: nothing new took effect,
                 the plant keeps holding what it held over step k-1 (a stale step; brakes
                 before the first answer takes effect).
``answered[k]``  the controller answered state k (False: it never saw it, or skipped it).

The trace is relative (lags, not indices), so a trace recorded at one length is replayed on a
run of another by repeating it (`TimingTrace.fit`). Every function here is pure and seeded: the
same arguments give the same trace, so a test or a study holds a law on it deterministically.
Traces recorded on a loaded host live in ``tvsl_control/data/timing/*.npz``
(`load_trace`, `recorded_traces`; tvsl_control/bag/timing_trace.py makes one from a bag).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .command_timing import CommandSchedule

KEEP = -1  # lag of a step at which nothing new took effect


class TraceError(ValueError):
    """A timing trace that no plant could produce (an answer held before it was computed, or
    an answer to a state the controller did not answer)."""


@dataclass(frozen=True)
class TimingTrace:
    """`lag` (N,) int and `answered` (N,) bool of the module docstring; `name` says where it
    came from, `sample_time` [s] the period it was recorded at (0: synthetic)."""

    lag: np.ndarray
    answered: np.ndarray
    name: str = ''
    sample_time: float = 0.0

    def __post_init__(self):
        lag = np.asarray(self.lag, dtype=np.int64)
        ans = np.asarray(self.answered, dtype=bool)
        if lag.ndim != 1 or ans.shape != lag.shape:
            raise TraceError(f'lag {lag.shape} and answered {ans.shape} must be two (N,) arrays')
        if np.any(lag < KEEP):
            raise TraceError(f'lag must be >= 0 or {KEEP} (keep holding)')
        k = np.arange(lag.size)
        new = lag >= 0
        if np.any(lag[new] > k[new]):
            raise TraceError('an answer is held before its state was sampled (lag > k)')
        if not np.all(ans[(k - lag)[new]]):
            raise TraceError('an answer to a state the controller did not answer is held')
        lag.setflags(write=False)
        ans.setflags(write=False)
        object.__setattr__(self, 'lag', lag)
        object.__setattr__(self, 'answered', ans)

    def __len__(self) -> int:
        return int(self.lag.size)

    def held(self) -> np.ndarray:
        """Per step, the index of the state whose answer is held over it (-1: none yet)."""
        k = np.arange(self.lag.size)
        return _hold(np.where(self.lag >= 0, k - self.lag, -1))

    def fit(self, n_steps: int) -> 'TimingTrace':
        """The trace for a run of `n_steps`: cut, or repeated from the step after its first
        answer took effect (the repeat's lags are counted from its own steps, so valid)."""
        n = int(n_steps)
        if n <= len(self):
            return self._sliced(n)
        first = int(np.argmax(self.lag >= 0)) if np.any(self.lag >= 0) else len(self)
        body = slice(first + 1, None)
        lag, ans = list(self.lag), list(self.answered)
        base_lag, base_ans = self.lag[body], self.answered[body]
        if base_lag.size == 0:
            raise TraceError('a trace with no answer held cannot be repeated')
        while len(lag) < n:
            start = len(lag)
            lag.extend(base_lag.tolist())
            ans.extend(base_ans.tolist())
            # an answer of the repeat that refers back past its start refers to the body's last
            # answered states; make them answered so the trace stays one a plant could produce
            for k in range(start, len(lag)):
                if lag[k] >= 0:
                    ans[k - lag[k]] = True
        return TimingTrace(np.array(lag[:n]), np.array(ans[:n]), self.name, self.sample_time)

    def _sliced(self, n: int) -> 'TimingTrace':
        return TimingTrace(self.lag[:n], self.answered[:n], self.name, self.sample_time)

    def stale_share(self) -> float:
        """Share of the steps after the first answer took effect at which nothing new did."""
        new = self.lag >= 0
        if not np.any(new):
            return 1.0
        after = self.lag[int(np.argmax(new)) + 1:]
        return float(np.mean(after < 0)) if after.size else 0.0

    def summary(self) -> dict:
        """Stale share, longest stale run, the lags that took effect (median, max), answered
        share: the figures the README's envelope rows quote."""
        new = self.lag[self.lag >= 0]
        runs = _runs(self.lag < 0)
        return {'steps': len(self), 'stale_share': self.stale_share(),
                'longest_stale_run': int(max(runs, default=0)),
                'lag_median': float(np.median(new)) if new.size else float('nan'),
                'lag_max': int(new.max()) if new.size else -1,
                'answered_share': float(np.mean(self.answered))}


def _hold(idx: np.ndarray) -> np.ndarray:
    out = idx.copy()
    for k in range(1, out.size):
        if out[k] < 0:
            out[k] = out[k - 1]
    return out


def _runs(mask: np.ndarray) -> list[int]:
    runs, n = [], 0
    for x in mask.tolist():
        if x:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    if n:
        runs.append(n)
    return runs


def constant(n_steps: int, delay: int) -> TimingTrace:
    """Every answer held `delay` periods after its state: ``command_delay`` = delay."""
    return from_delays(np.full(int(n_steps), int(delay)))


def from_delays(delays, name: str = '') -> TimingTrace:
    """The trace of per-answer delays under arm_sim's schedule (core/sim/command_timing.py: answer j
    takes effect at step j + d_j; one that would do so before an older one still in flight takes
    its place, the newest wins): ``simulate(command_timing=from_delays(d))`` is
    ``simulate(command_delay=d)`` step for step."""
    d = np.asarray(delays, dtype=np.int64)
    if np.any(d < 0):
        raise TraceError(f'delays must be >= 0, got {int(d.min())}')
    schedule = CommandSchedule(1.0)
    lag = np.full(d.size, KEEP, dtype=np.int64)
    for k in range(d.size):
        schedule.add(k + int(d[k]), 0.0, k)
        _, took = schedule.take(k)
        if took:
            lag[k] = k - schedule.held
    return TimingTrace(lag, np.ones(d.size, dtype=bool), name or 'delays')


def from_effect_steps(effect, answered, name: str = '') -> TimingTrace:
    """The trace where the answer to state j takes effect at step ``effect[j]`` (-1: never,
    dropped): at each step the newest answer that has taken effect by then is held."""
    effect = np.asarray(effect, dtype=np.int64)
    answered = np.asarray(answered, dtype=bool)
    n = effect.size
    lag = np.full(n, KEEP, dtype=np.int64)
    newest = -1
    for k_eff, j in sorted((int(e), j) for j, e in enumerate(effect.tolist())
                           if e >= 0 and answered[j]):
        if k_eff < n and j > newest and k_eff >= j:
            # several answers taking effect at one step: the newest wins
            if lag[k_eff] >= 0 and k_eff - lag[k_eff] > j:
                continue
            lag[k_eff] = k_eff - j
            newest = j
    # an answer that took effect after a newer one is not held (the newest wins)
    held_seen = -1
    for k in range(n):
        if lag[k] >= 0:
            if k - lag[k] <= held_seen:
                lag[k] = KEEP
            else:
                held_seen = k - lag[k]
    return TimingTrace(lag, answered, name)


# -- synthetic faults (seeded) -----------------------------------------------------------------
def stale_runs(n_steps: int, delay: int = 1, runs: int = 20, length=(5, 50),
               seed: int = 0) -> TimingTrace:
    """`delay` periods late, with `runs` stale runs of `length` (min, max) steps at random: the
    answers computed during a run never take effect (the controller's were late and the next
    superseded them) and the plant holds the last one through it."""
    rng = np.random.default_rng(int(seed))
    n = int(n_steps)
    effect = np.arange(n) + int(delay)
    for _ in range(int(runs)):
        L = int(rng.integers(length[0], length[1] + 1))
        a = int(rng.integers(int(delay) + 1, max(n - L, int(delay) + 2)))
        effect[max(a - int(delay), 0):a - int(delay) + L] = -1
    return from_effect_steps(effect, np.ones(n, dtype=bool), f'stale runs {length[0]}-'
                             f'{length[1]} (seed {seed})')


def jumping_delay(n_steps: int, delays=(1, 2, 3, 4), hold=(5, 40), seed: int = 0) -> TimingTrace:
    """The real delay jumps among `delays` [periods], each held for `hold` (min, max) steps."""
    rng = np.random.default_rng(int(seed))
    n = int(n_steps)
    d = np.empty(n, dtype=np.int64)
    k = 0
    while k < n:
        L = int(rng.integers(hold[0], hold[1] + 1))
        d[k:k + L] = int(rng.choice(np.asarray(delays)))
        k += L
    return from_effect_steps(np.arange(n) + d, np.ones(n, dtype=bool),
                             f'delay jumping {min(delays)}-{max(delays)} (seed {seed})')


def bursts(n_steps: int, delay: int = 1, size=(2, 6), share: float = 0.5,
           seed: int = 0) -> TimingTrace:
    """States reach the controller in bursts of `size` (min, max) on `share` of the time: it
    answers only the newest of a burst (keep-last 1), which takes effect `delay` periods after
    the burst's last state; between bursts every state is answered `delay` periods late."""
    rng = np.random.default_rng(int(seed))
    n = int(n_steps)
    answered = np.ones(n, dtype=bool)
    effect = np.arange(n) + int(delay)
    k = 0
    while k < n:
        if rng.random() < share:
            B = int(rng.integers(size[0], size[1] + 1))
            answered[k:k + B - 1] = False
            effect[k:k + B - 1] = -1
            k += B
        else:
            k += 1
    answered[0] = True
    return from_effect_steps(effect, answered, f'bursts {size[0]}-{size[1]} (seed {seed})')


def stall(n_steps: int, delay: int = 1, at: int = 500, length: int = 50,
          every: int | None = None) -> TimingTrace:
    """The controller stalls for `length` steps from step `at` (and every `every` steps after):
    it answers none of those states, the plant holds its last answer, and then the controller
    answers the newest state, `delay` periods late."""
    n = int(n_steps)
    answered = np.ones(n, dtype=bool)
    starts = [int(at)] if every is None else list(range(int(at), n, int(every)))
    for a in starts:
        answered[a:a + int(length)] = False
    effect = np.where(answered, np.arange(n) + int(delay), -1)
    return from_effect_steps(effect, answered, f'stall {length} steps at {at}'
                             + (f' every {every}' if every else ''))


def drops(n_steps: int, delay: int = 1, share: float = 0.2, seed: int = 0) -> TimingTrace:
    """`share` of the answers lost at random (the plant holds the previous one a period more)."""
    rng = np.random.default_rng(int(seed))
    n = int(n_steps)
    effect = np.where(rng.random(n) < share, -1, np.arange(n) + int(delay))
    effect[0] = int(delay)
    return from_effect_steps(effect, np.ones(n, dtype=bool), f'drops {share:g} (seed {seed})')


# -- recorded traces ---------------------------------------------------------------------------
def data_dir() -> Path:
    """tvsl_control/data/timing: the traces recorded on a loaded host."""
    return Path(__file__).resolve().parents[2] / 'data' / 'timing'


def save_trace(trace: TimingTrace, path) -> Path:
    """An .npz of a few KB: lag (int16), answered (bool), name, sample_time."""
    path = Path(path)
    np.savez_compressed(path, lag=trace.lag.astype(np.int16), answered=trace.answered,
                        name=np.array(trace.name), sample_time=np.array(trace.sample_time))
    return path


def load_trace(path) -> TimingTrace:
    """A trace saved by `save_trace` (a name in `recorded_traces()`, or a path)."""
    p = Path(path)
    if not p.suffix:
        p = data_dir() / f'{p.name}.npz'
    with np.load(p) as z:
        return TimingTrace(z['lag'].astype(np.int64), z['answered'], str(z['name']),
                           float(z['sample_time']))


def recorded_traces() -> tuple[str, ...]:
    """The names of the recorded traces shipped with the package (sorted)."""
    d = data_dir()
    return tuple(sorted(p.stem for p in d.glob('*.npz'))) if d.is_dir() else ()


__all__ = ['TimingTrace', 'TraceError', 'KEEP', 'constant', 'from_delays', 'from_effect_steps',
           'stale_runs', 'jumping_delay', 'bursts', 'stall', 'drops', 'load_trace',
           'save_trace', 'recorded_traces', 'data_dir']
