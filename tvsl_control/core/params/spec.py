"""The declaration of a node parameter (`Param`) and its rule checks, and the recorder's table.

Kept apart from `core.params.tables` (the laws' and the plant's tables and builders, which import the
dynamics): mcap_recorder needs only this, and starts without loading Pinocchio.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class ParameterError(ValueError):
    """A parameter value breaks a rule; the message names the parameter and the rule."""


@dataclass(frozen=True)
class Param:
    """One parameter: ``kind`` is 'double', 'double[]', 'string', 'string[]', 'bool', 'int' or
    'int[]'."""

    name: str
    default: object
    kind: str
    unit: str
    description: str
    live: bool = True
    low: float | None = None
    high: float | None = None
    choices: tuple = field(default=())
    low_open: bool = False    # True: low itself is refused (x > low), else x >= low
    high_open: bool = False   # True: x < high, else x <= high

    def bounds_text(self) -> str:
        """The rule of low / high: '>= 0', '> 0', '[1e-05, 1]', '(0, 1)'; '' if none."""
        if self.low is None and self.high is None:
            return ''
        if self.high is None:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        if self.low is None:
            return f"{'<' if self.high_open else '<='} {self.high:g}"
        return (f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}"
                f"{')' if self.high_open else ']'}")

    def check(self, value) -> None:
        """ParameterError naming the rule if `value` (every element of an array) breaks
        low / high; non-numeric values are left to the builders' own errors."""
        if self.low is None and self.high is None:
            return
        if type(value) in (int, float):  # most parameters: no array round trip (a live
            vals = value                 # target's check runs inside the control loop)
        else:
            try:
                vals = np.asarray(value, dtype=float).ravel()
            except (TypeError, ValueError):
                return
        lo_ok = True if self.low is None else (vals > self.low if self.low_open
                                                else vals >= self.low)
        hi_ok = True if self.high is None else (vals < self.high if self.high_open
                                                 else vals <= self.high)
        if not (lo_ok & hi_ok if type(vals) is float or type(vals) is int
                else np.all(lo_ok & hi_ok)):
            shown = value.tolist() if isinstance(value, np.ndarray) else value
            every = ' (every element)' if np.ndim(value) else ''
            rule = self.bounds_text()
            rule = rule if rule[0] in '<>' else f'in {rule}'
            raise ParameterError(f'{self.name} = {shown!r} must be {rule}{every}')


def _p(*args, **kw) -> Param:
    return Param(*args, **kw)


def defaults(table) -> dict:
    return {p.name: p.default for p in table}


def check_bounds(table, params: dict) -> None:
    """Every value of `params` within its table entry's low / high (ParameterError), so that
    the builders refuse exactly what the descriptors and the parameter reference state."""
    for p in table:
        if p.name in params:
            p.check(params[p.name])


#: Real-time scheduling of a node's process (nodes/scheduling.py), ros2_control_node's names and
#: meaning. Applied before the node's DDS participant exists, so read-only. The default is the
#: ordinary scheduler: these nodes also run lockstep simulations and tests, CPU-bound loops that
#: SCHED_FIFO would let starve a host without RT throttling; config/hardware.yaml asks what
#: ros2_control_node asks on a robot (50, memory locked).
SCHEDULING_PARAMS = (
    _p('thread_priority', 0, 'int', '-', "0: the ordinary scheduler; 1-99: SCHED_FIFO at that "
       "priority for every thread of the node, its DDS threads included (ros2_control_node "
       "asks 50); refused with lockstep: true (a lockstep loop never sleeps)", live=False,
       low=0, high=99),
    _p('lock_memory', False, 'bool', '-', 'lock the process memory in RAM (mlockall '
       'MCL_CURRENT | MCL_FUTURE): no page faults on the loop', live=False),
    _p('cpu_affinity', [], 'int[]', '-', "the CPUs the node's threads may run on; empty: any",
       live=False, low=0),
    _p('cpu_dma_latency', -1, 'int', 'us', 'the longest wake-up latency the CPUs may take '
       'while the node runs (Linux PM QoS, /dev/cpu_dma_latency, as cyclictest asks: 0 keeps '
       'idle CPUs polling instead of halting); machine-wide while it is held; -1: not asked',
       live=False, low=-1, high=2_000_000_000),
)

RECORDER_PARAMS = (
    _p('output', 'bag_<YYYY_MM_DD-HH_MM_SS>', 'string', '-', 'bag directory to create '
       '(default: bag_ and the start time)', live=False),
    _p('topics', ['joint_states', 'effort_controller/commands', 'smc_controller/reference',
                  'smc_controller/sliding', 'smc_controller/motion',
                  'smc_controller/joint_trajectory', '/clock'], 'string[]', '-',
       'topics to record; relative names resolve in the node namespace', live=False),
    _p('overwrite', False, 'bool', '-', 'replace an existing bag in output', live=False),
    _p('flush_period', 1.0, 'double', 's', 'longest time a received message stays unwritten '
       '(a chunk is closed at least this often)', live=False, low=0.0),
)
