"""Chunk payloads of an MCAP file: decompression and CRC check, in the walk's own thread.

A bag from ``ros2 bag record -s mcap`` has zstd chunks of 768 KiB (rosbag2 uses
``mcap::McapWriterOptions``' defaults). `prepare` decompresses a chunk (one decompressor
object reused per codec, zstandard's ``readinto`` straight into place) and checks its CRC.
`Inflater` places the chunks of a walk one after another in a `Segment`: a buffer of
SEGMENT_BYTES that holds consecutive chunks, so that a window of the streaming reader reads
its chunks where they were decompressed (no copy into an arena of its own; a window ends
where a segment ends). A segment's buffer is reused once every chunk in it is done and
nothing views it any more: a new process first touching fresh memory is slow on a virtual
machine (BENCHMARKS.md, the itae_report figure).

This replaces a read-ahead thread and a walk in a forked child process (bag/walker.py):
BENCHMARKS.md, "Speed mechanisms", says what they bought and why they went.
"""
from __future__ import annotations

import struct
import zlib
from typing import Callable, Optional

import numpy as np

from .errors import BagError

#: Bytes of a segment (a chunk larger than this gets a segment of its own size). About one
#: window of the streaming reader (mcap_file.windows ends a window where a segment ends):
#: ~100 k messages of a pipeline bag.
SEGMENT_BYTES = 16 << 20

#: Buffers kept for reuse: the one a window reads and the one being filled.
SEGMENTS = 2

_u64 = struct.Struct('<Q').unpack_from
_chunk_head = struct.Struct('<QQQI').unpack_from     # start, end, uncompressed size, crc
_u32 = struct.Struct('<I').unpack_from


def decompressor(name: str) -> Callable[[memoryview, memoryview], int]:
    """``into(src, dst) -> n``: decompresses `src` into `dst` (sized to the chunk's stated
    uncompressed size) and returns the number of bytes the payload holds (> len(dst) if it
    holds more). One decompressor object per call of this function, reused for every chunk.
    Raises BagError if the codec is not supported or not installed."""
    if name == 'zstd':
        try:
            import zstandard
        except ImportError:
            zstandard = None
        if zstandard is not None:
            dctx = zstandard.ZstdDecompressor()

            def into(src, dst, _d=dctx):
                # readinto writes straight into the buffer (GIL released); one more byte
                # read tells a payload longer than stated from one of the stated size
                with _d.stream_reader(src, read_across_frames=True) as r:
                    n = 0
                    while n < len(dst):
                        k = r.readinto(dst[n:])
                        if not k:
                            return n
                        n += k
                    return n + len(r.read(1))
            return into
        for module in ('compression.zstd', 'backports.zstd'):
            try:
                mod = __import__(module, fromlist=['decompress'])
            except ImportError:
                continue
            return _copying(mod.decompress)
        raise BagError('bag uses zstd chunk compression but no zstd module is installed')
    if name == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise BagError('bag uses lz4 chunk compression but lz4 is not installed') from None
        return _copying(lz4.frame.decompress)
    raise BagError(f'unsupported chunk compression {name!r}')


def _copying(decompress: Callable[[bytes], bytes]) -> Callable[[memoryview, memoryview], int]:
    def into(src, dst):
        out = decompress(src)
        if len(out) <= len(dst):
            dst[:len(out)] = out
        return len(out)
    return into


class Chunk:
    """Where one chunk's records are: ``payload`` (its decompressed records, a view of
    bytes ``offset`` on of its ``segment``) or, uncompressed, ``data_start`` / ``data_end``
    in the file; ``crc_ok``."""

    __slots__ = ('file_pos', 'usize', 'compression', 'data_start', 'data_end', 'payload',
                 'segment', 'offset', 'crc_ok')

    def __init__(self, file_pos, usize, compression, data_start, data_end):
        self.file_pos, self.usize, self.compression = file_pos, usize, compression
        self.data_start, self.data_end = data_start, data_end
        self.payload: Optional[memoryview] = None
        self.segment: Optional[Segment] = None    # where the payload is (compressed chunks)
        self.offset = 0                           # ... from this byte of the segment on
        self.crc_ok = True


class Segment:
    """Decompressed chunks one after another in one buffer (``buf[:fill]``). Once it is
    sealed (its filler moved on) and no chunk in it is held, its buffer goes back to its
    `Inflater` for reuse (unless something still views it: then it is left to the
    collector)."""

    __slots__ = ('buf', 'fill', 'holds', 'sealed', '_owner')

    def __init__(self, buf: bytearray, owner: 'Inflater'):
        self.buf, self.fill, self.holds, self.sealed = buf, 0, 0, False
        self._owner = owner

    def array(self) -> np.ndarray:
        return np.frombuffer(self.buf, dtype=np.uint8, count=self.fill)

    def place(self, n: int) -> tuple[int, memoryview]:
        """(offset, view) of the next `n` bytes, held until `drop`."""
        off = self.fill
        self.fill += n
        self.holds += 1
        return off, memoryview(self.buf)[off:off + n]

    def drop(self) -> None:
        self.holds -= 1
        if self.sealed and self.holds == 0:
            self._recycle()

    def seal(self) -> None:
        self.sealed = True
        if self.holds == 0:
            self._recycle()

    def _recycle(self) -> None:
        buf, self.buf = self.buf, None
        if buf is not None:
            self._owner._give_back(buf)


def chunk_header(buf, body: int, end: int) -> Chunk:
    """The header of the chunk record whose body starts at `body` (raises ValueError or
    struct.error if it does not fit in the record)."""
    _start, _end, usize, _crc = _chunk_head(buf, body)
    n = _u32(buf, body + 28)[0]
    q = body + 32 + n
    if q + 8 > end:
        raise ValueError('chunk header past record end')
    compression = bytes(buf[body + 32:q]).decode('utf-8')
    rlen = _u64(buf, q)[0]
    data_start = q + 8
    if data_start + rlen > end:
        raise ValueError('chunk records past record end')
    return Chunk(body - 9, usize, compression, data_start, data_start + rlen)


def _forfeit(c: Chunk, dst: memoryview) -> None:
    dst.release()
    if c.segment is not None:
        c.segment.drop()
        c.segment = None


def prepare(buf, body: int, end: int, verify_crc: bool, into: dict,
            place: Optional[Callable[[Chunk], Optional[memoryview]]] = None) -> Optional[Chunk]:
    """Header, payload and CRC verdict of the chunk whose body is at `body`. `into` caches
    one decompressor per codec; `place(chunk)` gives the view its payload is decompressed
    into (default: a fresh buffer), or None to give up (then this returns None).
    Raises ValueError / struct.error for a malformed record, BagError for a codec."""
    c = chunk_header(buf, body, end)
    crc = _u32(buf, body + 24)[0]
    with memoryview(buf)[c.data_start:c.data_end] as src:
        if c.compression:
            codec = into.get(c.compression)
            if codec is None:
                codec = into[c.compression] = decompressor(c.compression)
            dst = place(c) if place is not None else memoryview(bytearray(c.usize))
            if dst is None:
                return None
            try:
                n = codec(src, dst)
            except BaseException as exc:
                _forfeit(c, dst)
                if not isinstance(exc, Exception):
                    raise
                # each codec has its own error type
                raise ValueError(f'{c.compression} payload does not decompress '
                                 f'({type(exc).__name__}: {exc})') from None
            if n != c.usize:
                _forfeit(c, dst)
                raise ValueError('decompressed size mismatch')
            c.payload = dst
            data = dst
        else:
            data = src
        if verify_crc and crc:
            c.crc_ok = zlib.crc32(data) == crc
    return c


class Inflater:
    """The chunks of mapped MCAP `buf`, prepared (`prepare`) when the walk asks for them:
    `take(body, end)` gives the chunk whose body is at `body`, its payload in a `Segment`;
    `done(chunk)` lets go of it (its segment's buffer is reused once nothing in it is held);
    `close()` seals the last segment (idempotent)."""

    def __init__(self, buf, size: int, start: int, verify_crc: bool):
        self._buf, self._verify = buf, verify_crc
        self._codecs: dict = {}
        self._spare: list = []             # buffers to reuse, at most SEGMENTS
        self._segment: Optional[Segment] = None

    def take(self, body: int, end: int) -> Chunk:
        return prepare(self._buf, body, end, self._verify, self._codecs, self._place)

    def _place(self, c: Chunk) -> memoryview:
        seg = self._segment
        if seg is None or seg.fill + c.usize > len(seg.buf):
            if seg is not None:
                seg.seal()
            buf = self._spare.pop() if self._spare else bytearray(SEGMENT_BYTES)
            if len(buf) < c.usize:
                buf = bytearray(c.usize)
            seg = self._segment = Segment(buf, self)
        c.segment = seg
        c.offset, view = seg.place(c.usize)
        return view

    def _give_back(self, buf: bytearray) -> None:
        try:                               # refused while a view of it is exported
            buf.append(0)
            buf.pop()
        except BufferError:
            return
        if len(self._spare) < SEGMENTS and len(buf) == SEGMENT_BYTES:
            self._spare.append(buf)

    @staticmethod
    def done(chunk: Chunk) -> None:
        """Lets go of `chunk`'s payload (idempotent)."""
        if chunk.payload is not None:
            try:
                chunk.payload.release()
            except BufferError:
                pass
            chunk.payload = None
        if chunk.segment is not None:
            chunk.segment.drop()
            chunk.segment = None

    def close(self) -> None:
        if self._segment is not None:
            self._segment.seal()
            self._segment = None


__all__ = ['Chunk', 'Segment', 'Inflater', 'prepare', 'decompressor', 'chunk_header',
           'SEGMENT_BYTES', 'SEGMENTS']
