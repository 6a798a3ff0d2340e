"""Write an in-process run as the bag the node pipeline would record (same topics, same meaning).

Lets batch runs, studies and benchmarks use the bag tools (itae_report, bag_play) unchanged.
"""
from __future__ import annotations

import numpy as np

from ..wire import float64_multi_array, joint_state
from .writer import BagWriter

STATES = '/joint_states'
COMMANDS = '/effort_controller/commands'
REFERENCE = '/smc_controller/reference'
SLIDING = '/smc_controller/sliding'


def write_run_bag(directory, result, names, *, overwrite: bool = False,
                  start_ns: int = 1_000_000_000) -> int:
    """Write a `SimResult` as joint_states / commands / reference / sliding; returns messages.

    State k has stamp t_k and effort = torque of the step that ended at t_k (as arm_sim
    publishes it); log times are the stamps shifted by `start_ns` (no receive latency).
    """
    names = list(names)
    count = 0
    with BagWriter(directory, overwrite=overwrite) as bag:
        for topic, type_name in ((STATES, 'sensor_msgs/msg/JointState'),
                                 (COMMANDS, 'std_msgs/msg/Float64MultiArray'),
                                 (REFERENCE, 'sensor_msgs/msg/JointState'),
                                 (SLIDING, 'sensor_msgs/msg/JointState')):
            bag.add_topic(topic, type_name)
        zero = np.zeros(len(names))
        js, fma = joint_state.encode, float64_multi_array.encode
        for k in range(result.t.size):
            stamp = int(round(result.t[k] * 1e9))
            log = start_ns + stamp
            applied = result.u[k - 1] if k else zero
            bag.write(STATES, js(stamp, names, result.q[k], result.dq[k], applied), log)
            bag.write(REFERENCE, js(stamp, names, result.q_d[k], result.dq_d[k]), log)
            bag.write(SLIDING, js(stamp, names, result.s[k], result.c[k], result.gain[k]), log)
            bag.write(COMMANDS, fma(result.u[k]), log + 1000)
            count += 4
    return count
