"""The QoS of smc_controller's command publisher, chosen for a robot rather than a recorder.

``effort_controller/commands`` is keep-last 1: a torque is only worth applying in the period it
was computed for, so after a network stall a robot must get the newest command, not a backlog of
stale ones (a reliable writer with a deeper history re-sends every unacknowledged sample, in
order). Reliability stays ``reliable`` by default: ros2_control's forward command controllers
(JointGroupEffortController) subscribe with the system default QoS, which is reliable, and a
best-effort writer does not match a reliable reader -- the robot would never hear the
controller. Reliable with depth 1 still drops an unacknowledged older sample as soon as a newer
one is written, so it cannot build a backlog.

The reliability (and depth, history, durability) are parameters: the node creates the
publisher with ``QoSOverridingOptions.with_default_policies()``, so the standard ROS 2
``qos_overrides`` parameters apply, e.g. in a params file::

    smc_controller:
      ros__parameters:
        qos_overrides:
          /effort_controller/commands:
            publisher:
              reliability: best_effort

(the topic is the fully qualified name: ``/<namespace>/effort_controller/commands`` under a
namespace). The joint_states subscription takes the same ``qos_overrides`` (``subscription``).
A recorder on a loaded machine may then miss commands that a deeper history would have
repaired; the bag's joint_states carry the applied effort (arm_sim), which is what the reports
use.
"""
from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

COMMAND_DEPTH = 1


def command_qos() -> QoSProfile:
    """Keep-last 1, reliable, volatile: the defaults of the command publisher (module doc)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=COMMAND_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE)
