"""sensor_msgs/msg/JointState on the wire.

Layout: encapsulation (4) | header.stamp sec i32, nanosec u32 | header.frame_id string |
name: u32 count, strings | position, velocity, effort: each u32 count, (pad to 8 if non-empty),
float64s. A stream's messages share every byte but the stamp and the numbers as long as the
names, frame_id and array lengths stay: the encoder packs one precomputed ``struct`` per such
layout, the column decoder compares each message with a template on exactly those bytes.
"""
from __future__ import annotations

import struct
from typing import Callable, Optional

import numpy as np

from .cdr import (ENC, U32, Cursor, DecodeError, Group, Layout, Stamp, decode_column as _column,
                  pad, read_doubles, read_string, string_bytes)

TYPE = 'sensor_msgs/msg/JointState'

_STAMP = struct.Struct('<iII').unpack_from  # sec, nanosec, length of the next string


class Header:
    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp, frame_id):
        self.stamp = stamp
        self.frame_id = frame_id


class JointStateView:
    """What a callback reads of a sensor_msgs/JointState (same field types as rclpy gives:
    ``name`` a list of str, the arrays ``array('d')``)."""

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')


# ============================================================== encode

def layout(frame_id: str, names, n_p: int, n_v: int, n_e: int):
    """(struct, (b0, b1, b2)) of one layout: pack ``ENC, sec, nanosec, b0, *position, b1,
    *velocity, b2, *effort``; the b's are the constant bytes between the variable fields."""
    buf = bytearray(12)  # encapsulation, sec, nanosec: the variable head

    def align(a: int) -> None:
        buf.extend(bytes(pad(len(buf), a)))

    def string(s: str) -> None:
        align(4)
        buf.extend(string_bytes(s))

    def seq_head(n: int) -> None:
        align(4)
        buf.extend(struct.pack('<I', n))
        if n:
            align(8)

    string(frame_id)
    align(4)
    buf.extend(struct.pack('<I', len(names)))
    for s in names:
        string(s)
    seq_head(n_p)
    blocks = [bytes(buf[12:])]
    for before, n in ((n_p, n_v), (n_v, n_e)):
        buf.extend(bytes(8 * before))
        start = len(buf)
        seq_head(n)
        blocks.append(bytes(buf[start:]))
    fmt = (f'<4siI{len(blocks[0])}s{n_p}d{len(blocks[1])}s{n_v}d'
           f'{len(blocks[2])}s{n_e}d')
    return struct.Struct(fmt), tuple(blocks)


class Encoder:
    """JointState -> CDR bytes, one cached ``struct`` per layout.

    Parameters
    ----------
    verify : callable(raw, msg) -> bool, optional
        called once for the first message of each new layout (by :meth:`encode_msg`); a layout
        it refuses (or that raises) goes to `fallback` from then on. The nodes pass rclpy's
        deserializer here; offline encoding passes nothing (test_wire.py holds the layouts to
        rclpy once).
    fallback : callable(msg) -> bytes, optional
        the serializer for refused layouts (rclpy's serialize_message in the nodes).
    """

    def __init__(self, verify: Optional[Callable] = None, fallback: Optional[Callable] = None):
        self._verify = verify
        self._fallback = fallback
        self._cache: dict = {}  # (frame_id, names, n_p, n_v, n_e) -> (Struct, blocks) or False

    def encode_msg(self, msg) -> bytes:
        """A sensor_msgs/JointState (or anything with its fields) as CDR bytes: the hot path."""
        h = msg.header
        st = h.stamp
        pos, vel, eff = msg.position, msg.velocity, msg.effort
        key = (h.frame_id, tuple(msg.name), len(pos), len(vel), len(eff))
        entry = self._cache.get(key)
        if entry is None:
            entry = self._cache[key] = self._new(key, msg)
        if entry is False:
            return self._fallback(msg)
        s, (b0, b1, b2) = entry
        return s.pack(ENC, st.sec, st.nanosec, b0, *pos, b1, *vel, b2, *eff)

    def encode(self, sec: int, nanosec: int, frame_id: str, names, position, velocity,
               effort) -> bytes:
        """The same bytes from the fields (no verification: for offline writers)."""
        key = (frame_id, tuple(names), len(position), len(velocity), len(effort))
        entry = self._cache.get(key)
        if entry is None or entry is False:
            entry = self._cache[key] = layout(*key)
        s, (b0, b1, b2) = entry
        return s.pack(ENC, sec, nanosec, b0, *position, b1, *velocity, b2, *effort)

    def _new(self, key, msg):
        if self._verify is None:
            return layout(*key)
        try:
            s, blocks = layout(*key)
            st = msg.header.stamp
            b0, b1, b2 = blocks
            raw = s.pack(ENC, st.sec, st.nanosec, b0, *msg.position, b1, *msg.velocity, b2,
                         *msg.effort)
            return (s, blocks) if self._verify(raw, msg) else False
        except Exception:  # noqa: BLE001 -- not provable: the fallback serializes this layout
            return False


_offline = Encoder()


def encode(stamp_ns: int, names, position, velocity=(), effort=(), frame_id: str = '') -> bytes:
    """sensor_msgs/msg/JointState as CDR bytes from a stamp [ns] and arrays (any float
    sequences; numpy arrays too): what the bag writers of in-process runs use."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    arrays = [np.asarray(a, dtype=float).ravel().tolist() for a in (position, velocity, effort)]
    return _offline.encode(sec, nsec, frame_id, list(names), *arrays)


# ============================================================== decode one

def decode(b, time: Callable = Stamp, fallback: Optional[Callable] = None, names=None):
    """One little-endian JointState -> :class:`JointStateView` (``header.stamp`` built by
    ``time(sec=, nanosec=)``). Anything else -- big endian, truncated, bad UTF-8 -- goes to
    ``fallback(b)`` if given (the nodes: rclpy's deserializer, for its exact errors), else
    raises DecodeError. `names`: a :class:`NameCache` for a stream's messages."""
    try:
        if b[:2] != b'\x00\x01':
            raise DecodeError('not little-endian CDR')
        sec, nsec, n = _STAMP(b, 4)
        end = 16 + n
        if n == 0 or end > len(b) or b[end - 1] != 0:
            raise DecodeError('bad frame_id')
        frame = b[16:end - 1].decode()
        p = end + pad(end, 4)
        last = names.last if names is not None else None
        if last is not None and last[0] == p and b.startswith(last[1], p):
            listed = list(last[2])  # the same bytes: the same names (the same str objects)
            p += len(last[1])
        else:
            start = p
            count = U32(b, p)[0]
            p += 4
            listed = []
            for _ in range(count):
                s, p = read_string(b, p)
                listed.append(s)
            if names is not None:
                names.last = (start, bytes(b[start:p]), tuple(listed))
        pos, p = read_doubles(b, p)
        vel, p = read_doubles(b, p)
        eff, p = read_doubles(b, p)
    except (ValueError, struct.error, IndexError) as exc:  # UnicodeDecodeError is a ValueError
        if fallback is not None:
            return fallback(b)
        raise DecodeError(f'not a JointState ({exc})') from None
    v = JointStateView()
    v.header = Header(time(sec=sec, nanosec=nsec), frame)
    v.name, v.position, v.velocity, v.effort = listed, pos, vel, eff
    return v


class NameCache:
    """The names of a stream's last JointState and their bytes: the next message with the same
    bytes at the same offset has the same names, taken without decoding each string again (most
    of a many-joint state's decode: BENCHMARKS.md, "urdf_plant"). One reference, swapped whole:
    safe to share between threads."""

    __slots__ = ('last',)

    def __init__(self):
        self.last = None  # (offset, bytes of the count and strings, names)


# ============================================================== decode a column

def template(data: bytes) -> Layout:
    """The layout of one message (either byte order): fields sec, nsec, position, velocity,
    effort; meta names, frame_id."""
    c = Cursor(data)
    fields = c.stamp()
    frame_id = c.string()
    names = tuple(c.string() for _ in range(c.u32()))
    for name in ('position', 'velocity', 'effort'):
        off, n = c.f64_seq()
        fields[name] = (off, c.e + 'f8', n)
    return Layout(tuple(c.check), fields, {'names': names, 'frame_id': frame_id})


def decode_column(u8: np.ndarray, pos: np.ndarray, lens: np.ndarray,
                  release: Optional[Callable] = None) -> list[Group]:
    """Every message at byte positions `pos` of `u8`, as groups of one layout each."""
    return _column(u8, pos, lens, template, release)


__all__ = ['TYPE', 'Encoder', 'JointStateView', 'NameCache', 'layout', 'encode', 'decode',
           'template', 'decode_column', 'DecodeError']
