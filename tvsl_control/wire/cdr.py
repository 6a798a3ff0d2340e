"""What the per-type layouts share: CDR alignment, the template cursor, the vectorised gather.

CDR here is XCDR1 as rmw_fastrtps writes it: a 4-byte encapsulation header (``00 01 00 00``,
little endian), then the fields, each aligned to its size counted from the end of the header;
strings are a u32 length (including the terminating NUL) and the bytes; sequences a u32 count
and the elements.
"""
from __future__ import annotations

import struct
from array import array
from typing import Callable, NamedTuple, Optional

import numpy as np

ENC = b'\x00\x01\x00\x00'  # CDR little endian, no options

U32 = struct.Struct('<I').unpack_from

#: Messages per gather batch of `decode_column` (keeps the scratch block a few MB).
BATCH = 1 << 16
#: Distinct layouts found by vectorised comparison before the rest is bucketed one by one.
MAX_TEMPLATES = 64


class DecodeError(ValueError):
    """Bytes that are not the layout asked for (truncated, big endian where the fast decoder
    wants little, a string without its NUL, ...)."""


def pad(p: int, align: int) -> int:
    """Padding before a field of `align` bytes at byte `p` of the buffer (payload starts at 4)."""
    return (-(p - 4)) % align


# ============================================================== decode one (hot path)

def read_doubles(b, p: int):
    """A little-endian CDR sequence<float64> at p: (array('d'), end)."""
    p += pad(p, 4)
    n = U32(b, p)[0]
    p += 4
    out = array('d')
    if n:
        p += pad(p, 8)
        end = p + 8 * n
        if end > len(b):
            raise DecodeError('sequence past the end of the message')
        out.frombytes(b[p:end])
        p = end
    return out, p


def read_string(b, p: int):
    """A CDR string at p: (str, end)."""
    p += pad(p, 4)
    n = U32(b, p)[0]
    p += 4
    end = p + n
    if n == 0 or end > len(b) or b[end - 1] != 0:
        raise DecodeError('bad string')
    return b[p:end - 1].decode(), end


def string_bytes(s: str) -> bytes:
    """A CDR string's length and bytes (UTF-8 and the NUL) from the start of its u32."""
    raw = s.encode() + b'\x00'
    return struct.pack('<I', len(raw)) + raw


class Stamp:
    """builtin_interfaces/Time's fields, for decoders given no message type of rclpy's."""

    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec: int = 0, nanosec: int = 0):
        self.sec = sec
        self.nanosec = nanosec

    def __eq__(self, other):
        return (self.sec, self.nanosec) == (getattr(other, 'sec', None),
                                            getattr(other, 'nanosec', None))

    def __repr__(self):
        return f'Stamp(sec={self.sec}, nanosec={self.nanosec})'


# ============================================================== templates (decode a column)

class Layout(NamedTuple):
    """One message's layout: the bytes that define it and where its numbers are."""
    check: tuple          # byte offsets (into data) that define the layout
    fields: dict          # name -> (offset, dtype, n): n None = scalar, else n-vector
    meta: dict            # decoded strings etc.


class Group(NamedTuple):
    """Messages of one stream that share a layout, with their field values."""
    rows: np.ndarray      # indices into the positions given to decode_column
    layout: Layout
    values: dict          # field -> (M,) or (M, n) array


class Cursor:
    """Walks one message (either byte order), recording the offsets that define its layout:
    the encapsulation, every count and every string's bytes (never padding, never numbers)."""

    def __init__(self, data: bytes):
        if len(data) < 4:
            raise DecodeError('CDR data shorter than its header')
        self.data = data
        self.little = bool(data[1] & 1)
        self.e = '<' if self.little else '>'
        self.p = 4
        self.check: list[int] = [0, 1]

    def align(self, n: int) -> None:
        self.p += (-(self.p - 4)) % n

    def u32(self, check: bool = True) -> int:
        self.align(4)
        if self.p + 4 > len(self.data):
            raise DecodeError('CDR data too short')
        v = struct.unpack_from(self.e + 'I', self.data, self.p)[0]
        if check:
            self.check.extend(range(self.p, self.p + 4))
        self.p += 4
        return v

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.p + n > len(self.data) or self.data[self.p + n - 1] != 0:
            raise DecodeError('bad CDR string')
        s = self.data[self.p:self.p + n - 1].decode('utf-8')
        self.check.extend(range(self.p, self.p + n - 1))
        self.p += n
        return s

    def scalar(self, code: str) -> int:
        size = struct.calcsize(code)
        self.align(size)
        if self.p + size > len(self.data):
            raise DecodeError('CDR data too short')
        off = self.p
        self.p += size
        return off

    def f64_seq(self) -> tuple[int, int]:
        n = self.u32()
        if n:
            self.align(8)
        off = self.p
        self.p += 8 * n
        if self.p > len(self.data):
            raise DecodeError('CDR sequence past data end')
        return off, n

    def stamp(self) -> dict:
        """builtin_interfaces/Time: the 'sec' and 'nsec' fields."""
        sec = self.scalar('i')
        nsec = self.scalar('I')
        return {'sec': (sec, self.e + 'i4', None), 'nsec': (nsec, self.e + 'u4', None)}


# ============================================================== vectorised gathers

def rows_view(u8: np.ndarray, width: int) -> np.ndarray:
    """Read-only (len - width + 1, width) view whose row p is bytes p .. p+width-1."""
    return np.lib.stride_tricks.as_strided(u8, shape=(len(u8) - width + 1, width),
                                           strides=(1, 1), writeable=False)


def gather(u8: np.ndarray, pos: np.ndarray, dtype: str, n: Optional[int] = None) -> np.ndarray:
    """Values of `dtype` at byte positions `pos` of `u8`: shape (M,), or (M, n) with n."""
    dt = np.dtype(dtype)
    count = 1 if n is None else n
    pos = np.asarray(pos, dtype=np.int64)
    if count == 0 or len(pos) == 0:
        shape = (len(pos),) if n is None else (len(pos), count)
        return np.zeros(shape, dtype=dt.newbyteorder('='))
    raw = rows_view(u8, dt.itemsize * count)[pos]    # (M, itemsize*count), C-contiguous
    out = raw.view(dt)
    out = out[:, 0] if n is None else out
    if not dt.isnative:
        out = out.astype(dt.newbyteorder('='))
    return out


def block(u8: np.ndarray, pos: np.ndarray, width: int) -> np.ndarray:
    """(M, width) uint8: the bytes pos .. pos+width-1 of each position (one gather pass)."""
    return rows_view(u8, width)[np.asarray(pos, dtype=np.int64)]


def column(blk: np.ndarray, off: int, dtype: str, n: Optional[int] = None) -> np.ndarray:
    """Values of `dtype` at byte offset `off` of each row of `blk`: (M,), or (M, n)."""
    dt = np.dtype(dtype)
    count = 1 if n is None else n
    out = np.ascontiguousarray(blk[:, off:off + dt.itemsize * count]).view(dt)
    out = out[:, 0] if n is None else out
    if not dt.isnative:
        out = out.astype(dt.newbyteorder('='))
    return out


def match_and_gather(u8: np.ndarray, pos: np.ndarray, data: bytes, layout: Layout,
                     release: Optional[Callable] = None) -> tuple[np.ndarray, dict]:
    """(ok, values): which messages at `pos` have the template's bytes at every offset of
    ``layout.check`` (compared as masked 64-bit words where the bounds allow), and the layout's
    fields of every message (rows with ok False hold garbage).

    One gather pass per batch over the bytes that the layout checks or reads, instead of one
    pass for the check and one per field: each pass costs ~35 ns per message, the copy of the
    extra bytes almost nothing. Batches of BATCH messages keep the scratch block small;
    `release(positions, width)` is called after each (to drop the pages read).
    """
    check = layout.check
    width = max(max(check) + 1, max((off + np.dtype(dt).itemsize * (1 if n is None else n)
                                     for off, dt, n in layout.fields.values()), default=0))
    wide = (width + 7) // 8 * 8
    if len(pos) and int(pos.max()) + wide <= len(u8) and len(data) >= wide:
        width = wide
    mask = np.zeros(width, dtype=np.uint8)
    mask[list(check)] = 0xFF
    tmpl = np.frombuffer(data, dtype=np.uint8, count=min(width, len(data)))
    tmpl = np.pad(tmpl, (0, width - len(tmpl))) & mask
    word = np.uint64 if width % 8 == 0 else np.uint8
    mask_w, tmpl_w = mask.view(word), tmpl.view(word)
    # compared: the words from the first to the last that hold a checked byte (numbers past
    # the last count, e.g. a JointState's efforts, need no comparison)
    used = np.flatnonzero(mask_w)
    lo, hi = int(used[0]), int(used[-1]) + 1
    mask_w, tmpl_w = mask_w[lo:hi], tmpl_w[lo:hi]
    M = len(pos)
    ok = np.empty(M, dtype=bool)
    values = {}
    for name, (off, dtype, n) in layout.fields.items():
        dt = np.dtype(dtype).newbyteorder('=')
        values[name] = np.empty((M,) if n is None else (M, n), dtype=dt)
    rows = rows_view(u8, width)
    for b in range(0, M, BATCH):
        blk = rows[pos[b:b + BATCH]]
        ok[b:b + BATCH] = ~np.any((blk.view(word)[:, lo:hi] & mask_w) != tmpl_w, axis=1)
        for name, (off, dtype, n) in layout.fields.items():
            if n != 0:           # a view of the block's bytes, copied once into the column
                dt = np.dtype(dtype)
                field = blk[:, off:off + dt.itemsize * (1 if n is None else n)].view(dt)
                values[name][b:b + BATCH] = field[:, 0] if n is None else field
        if release is not None:
            release(pos[b:b + BATCH], width)
    return ok, values


def _values(u8: np.ndarray, at: np.ndarray, layout: Layout) -> dict:
    values = {}
    for name, (off, dtype, n) in layout.fields.items():
        if n is None:
            values[name] = gather(u8, at + off, dtype)
        elif n:
            values[name] = gather(u8, at + off, dtype, n)
        else:
            values[name] = np.zeros((len(at), 0))
    return values


def _template(u8: np.ndarray, p: int, n: int, template: Callable[[bytes], Layout]):
    data = u8[p:p + n].tobytes()
    try:
        return data, template(data)
    except (ValueError, UnicodeDecodeError, struct.error) as exc:
        raise DecodeError(str(exc)) from None


def decode_column(u8: np.ndarray, pos: np.ndarray, lens: np.ndarray,
                  template: Callable[[bytes], Layout],
                  release: Optional[Callable] = None) -> list[Group]:
    """Groups of equal layout among the messages at byte positions `pos` (lengths `lens`) of
    `u8`, with their field values: the column form of a type's decoder.

    Up to MAX_TEMPLATES layouts are found by comparing every message with a template
    (vectorised); a stream with more distinct layouts than that (say, a counter in frame_id)
    has the rest bucketed by a per-message parse, still linear in the number of messages.
    Raises DecodeError if a message is not of the type `template` parses.
    """
    remaining = np.arange(len(pos))
    groups: list[Group] = []
    while len(remaining) and len(groups) < MAX_TEMPLATES:
        first = int(remaining[0])
        data, layout = _template(u8, int(pos[first]), int(lens[first]), template)
        cand = remaining[lens[remaining] == lens[first]]
        ok, values = match_and_gather(u8, pos[cand], data, layout, release)
        if ok.all():
            rows = cand
        else:
            rows = cand[ok]
            values = {k: v[ok] for k, v in values.items()}
        groups.append(Group(rows, layout, values))
        if len(rows) == len(remaining):
            remaining = remaining[:0]
            break
        mask = np.ones(len(remaining), dtype=bool)
        mask[np.searchsorted(remaining, rows)] = False
        remaining = remaining[mask]
    buckets: dict = {}
    for r in remaining.tolist():
        data, layout = _template(u8, int(pos[r]), int(lens[r]), template)
        key = (len(data), layout.check, bytes(data[c] for c in layout.check))
        buckets.setdefault(key, (layout, []))[1].append(r)
    for layout, rows in buckets.values():
        rows = np.array(rows, dtype=np.int64)
        groups.append(Group(rows, layout, _values(u8, pos[rows], layout)))
    return groups
