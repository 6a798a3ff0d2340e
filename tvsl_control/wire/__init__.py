"""The CDR (XCDR1) wire layout of each message type this package reads or writes, once.

One module per type -- :mod:`.joint_state` (sensor_msgs/msg/JointState),
:mod:`.float64_multi_array` (std_msgs/msg/Float64MultiArray), :mod:`.clock`
(rosgraph_msgs/msg/Clock) -- each with

* ``Encoder``: message object (or its fields) -> bytes, one precomputed ``struct`` per layout
  (names, array lengths, frame_id); the nodes' publishers and the bag writers use it;
* ``encode(...)``: the offline form (stamps in ns, numpy arrays), for bags written without rclpy;
* ``decode(b, ...)``: one message -> a view with the fields rclpy gives (the nodes' hot path);
* ``template(b)`` / ``decode_column(u8, pos, lens)``: the byte offsets that define one message's
  layout, and every message of a stream gathered at those offsets with numpy (the bag reader).

:mod:`.cdr` holds what the three share: alignment, the template cursor, the vectorised gather.
Nothing here imports rclpy: bags are written and read without it. test/test_wire.py holds
every layout to ``rclpy.serialization`` (bytes and values, edge cases).
"""
from . import clock, float64_multi_array, joint_state
from .cdr import DecodeError

BY_TYPE_NAME = {
    joint_state.TYPE: joint_state,
    float64_multi_array.TYPE: float64_multi_array,
    clock.TYPE: clock,
}

__all__ = ['joint_state', 'float64_multi_array', 'clock', 'DecodeError', 'BY_TYPE_NAME']
