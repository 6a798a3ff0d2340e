"""rosgraph_msgs/msg/Clock on the wire: encapsulation (4) | clock.sec i32 | clock.nanosec u32."""
from __future__ import annotations

import struct
from typing import Callable, Optional

import numpy as np

from .cdr import ENC, Cursor, DecodeError, Group, Layout, Stamp, decode_column as _column

TYPE = 'rosgraph_msgs/msg/Clock'

_PACK = struct.Struct('<4siI')


class ClockView:
    """What a callback reads of a rosgraph_msgs/Clock: ``clock`` (a Time)."""

    __slots__ = ('clock',)


class Encoder:
    """Clock -> CDR bytes (one layout: nothing to verify)."""

    def encode_msg(self, msg) -> bytes:
        c = msg.clock
        return _PACK.pack(ENC, c.sec, c.nanosec)

    @staticmethod
    def encode(sec: int, nanosec: int) -> bytes:
        return _PACK.pack(ENC, sec, nanosec)


def encode(time_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock at `time_ns` [ns] as CDR bytes."""
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return _PACK.pack(ENC, sec, nsec)


def _view(sec: int, nanosec: int) -> ClockView:
    v = ClockView()
    v.clock = Stamp(sec, nanosec)
    return v


def decode(b, make: Callable = _view, fallback: Optional[Callable] = None):
    """One little-endian Clock -> ``make(sec, nanosec)`` (default a :class:`ClockView`; the
    nodes build rclpy's Clock); anything else to ``fallback(b)``, else DecodeError."""
    if len(b) < 12 or b[:2] != b'\x00\x01':
        if fallback is not None:
            return fallback(b)
        raise DecodeError('not a little-endian Clock')
    sec, nsec = struct.unpack_from('<iI', b, 4)
    return make(sec, nsec)


def template(data: bytes) -> Layout:
    """The layout of one message (either byte order): fields sec, nsec."""
    c = Cursor(data)
    return Layout(tuple(c.check), c.stamp(), {})


def decode_column(u8: np.ndarray, pos: np.ndarray, lens: np.ndarray,
                  release: Optional[Callable] = None) -> list[Group]:
    """Every message at byte positions `pos` of `u8`, as groups of one layout each."""
    return _column(u8, pos, lens, template, release)


__all__ = ['TYPE', 'Encoder', 'ClockView', 'encode', 'decode', 'template', 'decode_column']
