"""std_msgs/msg/Float64MultiArray on the wire.

Layout: encapsulation (4) | layout.dim: u32 count, each (label string, size u32, stride u32) |
layout.data_offset u32 | data: u32 count, (pad to 8 if non-empty), float64s. The encoder and
the one-message decoder take the form the package publishes, an empty ``layout.dim``; the
column decoder (bags of anyone's) takes any.
"""
from __future__ import annotations

import struct
from typing import Callable, Optional

import numpy as np

from .cdr import ENC, U32, Cursor, DecodeError, Group, Layout, decode_column as _column, \
    read_doubles

TYPE = 'std_msgs/msg/Float64MultiArray'


class Float64MultiArrayView:
    """A Float64MultiArray with an empty ``layout.dim``: ``data`` an ``array('d')``;
    ``layout`` built on access (std_msgs' MultiArrayLayout: only a node asks for it)."""

    __slots__ = ('data', '_offset')

    @property
    def layout(self):
        from std_msgs.msg import MultiArrayLayout
        return MultiArrayLayout(data_offset=self._offset)


def layout(n: int) -> struct.Struct:
    """Pack ``ENC, 0 (no dim), data_offset, n, *data``."""
    return struct.Struct(f'<4sIII{"4x" if n else ""}{n}d')


class Encoder:
    """Float64MultiArray -> CDR bytes, one cached ``struct`` per length; `verify` and
    `fallback` as for :class:`tvsl_control.wire.joint_state.Encoder` (a message with a
    non-empty ``layout.dim`` always goes to `fallback`)."""

    def __init__(self, verify: Optional[Callable] = None, fallback: Optional[Callable] = None):
        self._verify = verify
        self._fallback = fallback
        self._cache: dict = {}  # n -> Struct or False

    def encode_msg(self, msg) -> bytes:
        data = msg.data
        lay = msg.layout
        if lay.dim:
            if self._fallback is None:
                raise DecodeError('Float64MultiArray with a layout.dim: no fast layout')
            return self._fallback(msg)
        n = len(data)
        s = self._cache.get(n)
        if s is None:
            s = self._cache[n] = self._new(msg)
        if s is False:
            return self._fallback(msg)
        return s.pack(ENC, 0, lay.data_offset, n, *data)

    def encode(self, data, data_offset: int = 0) -> bytes:
        """The same bytes from the values (empty layout.dim; no verification)."""
        n = len(data)
        s = self._cache.get(n)
        if s is None or s is False:
            s = self._cache[n] = layout(n)
        return s.pack(ENC, 0, data_offset, n, *data)

    def _new(self, msg):
        s = layout(len(msg.data))
        if self._verify is None:
            return s
        try:
            raw = s.pack(ENC, 0, msg.layout.data_offset, len(msg.data), *msg.data)
            return s if self._verify(raw, msg) else False
        except Exception:  # noqa: BLE001 -- not provable: the fallback serializes it
            return False


_offline = Encoder()


def encode(data) -> bytes:
    """std_msgs/msg/Float64MultiArray with an empty layout, as CDR bytes (any float sequence)."""
    return _offline.encode(np.asarray(data, dtype=float).ravel().tolist())


def decode(b, fallback: Optional[Callable] = None):
    """One little-endian Float64MultiArray with an empty ``layout.dim`` ->
    :class:`Float64MultiArrayView`; anything else to ``fallback(b)``, else DecodeError."""
    try:
        if b[:2] != b'\x00\x01' or U32(b, 4)[0] != 0:
            raise DecodeError('not little-endian CDR or a non-empty layout')
        offset = U32(b, 8)[0]
        data, _ = read_doubles(b, 12)
    except (ValueError, struct.error, IndexError) as exc:
        if fallback is not None:
            return fallback(b)
        raise DecodeError(f'not a Float64MultiArray without dims ({exc})') from None
    v = Float64MultiArrayView()
    v.data, v._offset = data, offset
    return v


def template(data: bytes) -> Layout:
    """The layout of one message (either byte order, any dims): field data; meta dims,
    data_offset."""
    c = Cursor(data)
    dims = []
    for _ in range(c.u32()):
        label = c.string()
        dims.append((label, c.u32(), c.u32()))
    data_offset = c.u32()
    off, n = c.f64_seq()
    return Layout(tuple(c.check), {'data': (off, c.e + 'f8', n)},
                  {'dims': tuple(dims), 'data_offset': data_offset})


def decode_column(u8: np.ndarray, pos: np.ndarray, lens: np.ndarray,
                  release: Optional[Callable] = None) -> list[Group]:
    """Every message at byte positions `pos` of `u8`, as groups of one layout each."""
    return _column(u8, pos, lens, template, release)


__all__ = ['TYPE', 'Encoder', 'Float64MultiArrayView', 'layout', 'encode', 'decode',
           'template', 'decode_column']
