"""Encoding of the few message types this package writes offline, as CDR (XCDR1, little endian).

Used to turn in-process runs into bags (reports of batch runs, benchmark bags) without rclpy.
rclpy.serialization.deserialize_message reads them back as the same messages (padding bytes
are zero where rclpy leaves them undefined); test_report.py checks it.
"""
from __future__ import annotations

import struct

import numpy as np

_HEADER = b'\x00\x01\x00\x00'  # CDR_LE encapsulation


class _Buf:
    def __init__(self):
        self.b = bytearray(_HEADER)

    def align(self, n: int):
        pad = (-(len(self.b) - 4)) % n
        self.b += b'\x00' * pad

    def u32(self, x: int):
        self.align(4)
        self.b += struct.pack('<I', x)

    def string(self, s: str):
        raw = s.encode() + b'\x00'
        self.u32(len(raw))
        self.b += raw

    def f64_seq(self, a: np.ndarray):
        self.u32(len(a))
        if len(a):
            self.align(8)
            self.b += np.asarray(a, dtype='<f8').tobytes()


def joint_state(stamp_ns: int, names, position, velocity=(), effort=(), frame_id: str = '') -> bytes:
    """sensor_msgs/msg/JointState as CDR bytes."""
    buf = _Buf()
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    buf.b += struct.pack('<iI', sec, nsec)
    buf.string(frame_id)
    buf.u32(len(names))
    for n in names:
        buf.string(n)
    for a in (position, velocity, effort):
        buf.f64_seq(np.asarray(a, dtype=float))
    return bytes(buf.b)


def float64_multi_array(data) -> bytes:
    """std_msgs/msg/Float64MultiArray with an empty layout, as CDR bytes."""
    buf = _Buf()
    buf.u32(0)        # layout.dim: empty sequence
    buf.u32(0)        # layout.data_offset
    buf.f64_seq(np.asarray(data, dtype=float))
    return bytes(buf.b)
