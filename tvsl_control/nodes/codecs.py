"""The wire layouts (tvsl_control.wire) bound to rclpy's message types, for the nodes' hot path.

* :func:`decoders`: raw CDR -> a view with the fields rclpy gives (``header.stamp`` a real
  ``builtin_interfaces/Time``, arrays ``array('d')``); anything unusual (big endian, a
  MultiArray with ``layout.dim``, truncated bytes) goes through rclpy's deserializer, for its
  exact result or error.
* :func:`encoders`: message -> CDR bytes with one precomputed ``struct`` per layout; every new
  layout (names, array lengths, frame_id) is checked once against rclpy's deserializer, and one
  it cannot prove goes through ``rclpy.serialization`` as does a MultiArray with ``layout.dim``.
* :func:`publisher`: a publisher whose ``publish(msg)`` sends those bytes.

Why: rclpy's message conversion costs 17 us to take a JointState and 6 us to publish one
(BENCHMARKS.md, "Lockstep through DDS").
"""
from __future__ import annotations

from ..wire import clock as _clock, float64_multi_array as _fma, joint_state as _js
from ..wire.float64_multi_array import Float64MultiArrayView
from ..wire.joint_state import JointStateView
from .executor import lean_enabled


class _Decoders:
    """``joint_state``, ``float64_array``, ``clock``: bytes -> message (view); ``by_type``."""

    def __init__(self):
        from builtin_interfaces.msg import Time
        from rclpy.serialization import deserialize_message
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        def slow(msg_type):
            return lambda b: deserialize_message(b, msg_type)

        def clock(sec, nanosec):
            return Clock(clock=Time(sec=sec, nanosec=nanosec))

        js, fma, clk = slow(JointState), slow(Float64MultiArray), slow(Clock)
        names = _js.NameCache()  # one per process: a stream's names, decoded once
        self.joint_state = lambda b: _js.decode(b, Time, js, names)
        self.float64_array = lambda b: _fma.decode(b, fma)
        self.clock = lambda b: _clock.decode(b, clock, clk)
        self.by_type = {JointState: self.joint_state, Float64MultiArray: self.float64_array,
                        Clock: self.clock}


class _Encoders:
    """``joint_state``, ``float64_array``, ``clock``: message -> bytes; ``by_type``."""

    def __init__(self):
        from rclpy.serialization import deserialize_message, serialize_message
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        def same_joint_state(raw, msg) -> bool:
            back = deserialize_message(raw, JointState)
            h = msg.header
            return (back.header.stamp == h.stamp and back.header.frame_id == h.frame_id
                    and list(back.name) == list(msg.name)
                    and list(back.position) == list(msg.position)
                    and list(back.velocity) == list(msg.velocity)
                    and list(back.effort) == list(msg.effort))

        def same_float64_array(raw, msg) -> bool:
            back = deserialize_message(raw, Float64MultiArray)
            return (list(back.data) == list(msg.data) and not back.layout.dim
                    and back.layout.data_offset == msg.layout.data_offset)

        self.joint_state = _js.Encoder(same_joint_state, serialize_message).encode_msg
        self.float64_array = _fma.Encoder(same_float64_array, serialize_message).encode_msg
        self.clock = _clock.Encoder().encode_msg
        self.by_type = {JointState: self.joint_state, Float64MultiArray: self.float64_array,
                        Clock: self.clock}


_decoders = None
_encoders = None


def decoders() -> _Decoders:
    global _decoders
    if _decoders is None:
        _decoders = _Decoders()
    return _decoders


def encoders() -> _Encoders:
    global _encoders
    if _encoders is None:
        _encoders = _Encoders()
    return _encoders


class FastPublisher:
    """A Publisher whose ``publish(msg)`` sends bytes serialized by :func:`encoders` (or
    bytes as they are).

    Everything else (get_subscription_count, wait_for_all_acked, topic_name, ...) is the
    wrapped publisher's.
    """

    def __init__(self, pub, encode):
        self._pub = pub
        self._encode = encode
        self._raw = pub.handle.publish_raw

    def publish(self, msg) -> None:
        if isinstance(msg, bytes):
            self._raw(msg)
        else:
            self._raw(self._encode(msg))

    def __getattr__(self, name):
        return getattr(self._pub, name)


def publisher(pub):
    """`pub` unchanged (TVSL_EXECUTOR=default, or a type without codec), else a FastPublisher."""
    if not lean_enabled():
        return pub
    encode = encoders().by_type.get(pub.msg_type)
    return pub if encode is None else FastPublisher(pub, encode)


__all__ = ['decoders', 'encoders', 'publisher', 'FastPublisher', 'JointStateView',
           'Float64MultiArrayView']
