"""A timing trace (core/sim/timing_trace.py) from a recorded bag of arm_sim + smc_controller.

    python -m tvsl_control.bag.timing_trace BAG OUT.npz [--sample-time T] [--name NAME]

What the bag says, per step: ``joint_states`` k (stamp k T) carries in ``effort`` the torque
arm_sim held over step k-1; ``effort_controller/commands`` are the controller's answers in the
order it sent them, and ``smc_controller/reference`` (one per answer, the answered state's
stamp) says which state each answered. The torque held over a step is matched to the answer
whose command has exactly those values (``command_timing: next_period`` or ``sample`` hold one
command over a whole step; ``arrival`` holds a time-weighted mean, which matches none and reads
as a stale step): that answer's state gives the step's lag. A step held the same answer as the
previous one, or an unmatched torque (the brakes, a stop command, a mean): nothing new.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ..core.sim.timing_trace import KEEP, TimingTrace, save_trace
from .reader import read_bag


def trace_from_bag(directory, sample_time: float | None = None, name: str = '') -> TimingTrace:
    """The trace of the first motion in the bag (module docstring)."""
    bag = read_bag(directory)
    js = bag.joint_states('joint_states')
    cmd = bag.float64_multi_array('effort_controller/commands')
    ref = bag.joint_states('smc_controller/reference')
    stamps = js.stamp_ns
    if sample_time is None:
        steps = np.diff(np.unique(stamps))
        sample_time = float(np.median(steps)) * 1e-9
    T = float(sample_time)
    k_state = np.round((stamps - stamps.min()) * 1e-9 / T).astype(np.int64)
    n = int(k_state.max()) + 1
    k_answer = np.round((ref.stamp_ns - stamps.min()) * 1e-9 / T).astype(np.int64)
    m = min(len(cmd), len(k_answer))  # (a stop command after the last answer has no reference)
    answered = np.zeros(n, dtype=bool)
    answered[k_answer[:m][(k_answer[:m] >= 0) & (k_answer[:m] < n)]] = True
    by_value = {}
    for data, j in zip(cmd.data[:m], k_answer[:m].tolist()):
        by_value.setdefault(tuple(np.asarray(data, dtype=float).tolist()), j)
    effort = {}
    for k, e in zip(k_state.tolist(), js.effort):
        effort.setdefault(k, tuple(np.asarray(e, dtype=float).tolist()))
    lag = np.full(n, KEEP, dtype=np.int64)
    newest = -1
    for k in range(n - 1):
        j = by_value.get(effort.get(k + 1))
        if j is not None and j > newest and j <= k:
            lag[k] = k - j
            newest = j
    return TimingTrace(lag, answered, name or str(directory), T)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m tvsl_control.bag.timing_trace',
                                 description=__doc__.split('\n\n')[0])
    ap.add_argument('bag')
    ap.add_argument('out', help='the .npz to write')
    ap.add_argument('--sample-time', type=float, default=None, help='T [s] (default: the '
                    'median step of the joint_states stamps)')
    ap.add_argument('--name', default='', help='what the trace is (saved in it)')
    a = ap.parse_args(argv)
    trace = trace_from_bag(a.bag, a.sample_time, a.name)
    save_trace(trace, a.out)
    s = trace.summary()
    print(f"{a.out}: {s['steps']} steps, {100 * s['stale_share']:.1f} % stale, longest stale run "
          f"{s['longest_stale_run']}, lag median {s['lag_median']:g} max {s['lag_max']}, "
          f"{100 * s['answered_share']:.1f} % of the states answered")
    return 0


if __name__ == '__main__':
    sys.exit(main())
