"""Chunk payloads of an MCAP file: decompression and CRC check, ahead of the walk.

A bag from ``ros2 bag record -s mcap`` has zstd chunks of 768 KiB (rosbag2 uses
``mcap::McapWriterOptions``' defaults): decompressing them and checking their CRC costs about as
much CPU as the whole vectorised decode. Both run in C with the GIL released, so `Inflater`
does them in a background thread, a few chunks ahead of the record walk (mcap_file.McapFile)
that consumes them, while the main thread parses the chunks before: on two cores the
decompression is off the critical path. One decompressor object is reused, and it
decompresses each chunk straight to its place in a `Segment`: a reused buffer that holds
consecutive chunks one after another, so that a window of the streaming reader reads its
chunks where they were decompressed (without a copy into an arena of its own). A small
pool of segments circulates: a segment goes back to the pool once the filler has moved on
from it and every chunk in it is done (`Inflater.done`).

The thread is a pure read-ahead: it walks the top-level records itself and stops at the
first thing it does not understand. The walk asks for each chunk by file position; a chunk the
thread did not prepare (it stopped, or an error) is prepared in the caller's thread by the same
`prepare` function, so errors surface where and as they always did.
"""
from __future__ import annotations

import queue
import struct
import threading
import zlib
from typing import Callable, Optional

import numpy as np

from .errors import BagError

OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END, OP_FOOTER = 6, 7, 15, 2
MAGIC_SIZE = 8

#: Whether `McapFile` walks start an `Inflater` thread. Off, every chunk is prepared inline
#: by the same `prepare` (the benchmark's "before": one core does it all).
READ_AHEAD = True

#: Chunks prepared ahead of the walk: enough to ride out the scheduling jitter of a shared
#: machine, few enough that the read-ahead holds a few MB (768 KiB uncompressed each).
DEPTH = 8

#: Bytes of a segment (a chunk larger than this gets a segment of its own size). About one
#: window of the streaming reader (mcap_file.windows ends a window where a segment ends):
#: ~100 k messages of a pipeline bag.
SEGMENT_BYTES = 16 << 20

#: Segments in the pool: the one a window reads, the one being filled, one to spare.
SEGMENTS = 3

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
    """Decompressed chunks one after another in one buffer (``buf[:fill]``). It goes back
    to its pool when it is sealed (its filler moved on) and no chunk in it is held, as the
    pool token it was made from: its own buffer, reused unless something still views it (a
    resize tells: it raises; a fresh buffer then takes its place), or ``slot``, the index of
    one of the `Inflater`'s shared buffers (`retire` gives a fresh buffer back instead)."""

    __slots__ = ('buf', 'fill', 'holds', 'sealed', 'slot', '_token', '_pool', '_lock')

    def __init__(self, buf, slot: Optional[int], token, pool: queue.Queue,
                 lock: threading.Lock):
        self.buf, self.fill, self.holds, self.sealed = buf, 0, 0, False
        self.slot, self._token = slot, token
        self._pool, self._lock = pool, lock

    def array(self) -> np.ndarray:
        return np.frombuffer(self.buf, dtype=np.uint8, count=self.fill)

    def place(self, n: int) -> tuple[int, memoryview]:
        """(offset, view) of the next `n` bytes, held until `drop`."""
        off = self.fill
        self.fill += n
        with self._lock:
            self.holds += 1
        return off, memoryview(self.buf)[off:off + n]

    def retire(self) -> None:
        """Its shared buffer is not to be filled again (something in another process still
        views it)."""
        self._token = None

    def drop(self) -> None:
        with self._lock:
            self.holds -= 1
            free = self.sealed and self.holds == 0
        if free:
            self._recycle()

    def seal(self) -> None:
        with self._lock:
            self.sealed = True
            free = self.holds == 0
        if free:
            self._recycle()

    def _recycle(self) -> None:
        token = self._token
        if token is self.buf:
            try:
                token.append(0)
                token.pop()
            except BufferError:
                token = None
        self.buf = self._token = None
        _offer(self._pool, token)


def _offer(pool: queue.Queue, item) -> None:
    try:
        pool.put_nowait(item)
    except queue.Full:              # a fresh buffer made while the pool was empty
        pass


class _Filler:
    """Places one thread's chunks in segments from `pool`, one after another. A pool token
    is a buffer, None (a fresh buffer is made) or the index of a buffer of `shared`."""

    def __init__(self, pool: queue.Queue, lock: threading.Lock, wait: Callable,
                 shared: tuple = ()):
        self._pool, self._lock, self._wait, self._shared = pool, lock, wait, shared
        self.segment: Optional[Segment] = None

    def __call__(self, c: Chunk) -> Optional[memoryview]:
        """The view `c`'s payload goes to (``c.segment``, ``c.offset`` set); None if the
        filler was stopped while it waited for a segment."""
        seg = self.segment
        if seg is None or seg.fill + c.usize > len(seg.buf):
            self.seal()
            token = self._wait()
            if token is False:
                return None
            seg = self.segment = self._segment(token, c.usize)
        c.segment = seg
        c.offset, view = seg.place(c.usize)
        return view

    def _segment(self, token, usize: int) -> Segment:
        if isinstance(token, int):
            buf = self._shared[token]
            if len(buf) >= usize:
                return Segment(buf, token, token, self._pool, self._lock)
            # a chunk larger than a shared buffer: a buffer of its own, the token kept
            return Segment(bytearray(usize), None, token, self._pool, self._lock)
        buf = token
        if buf is None:
            buf = bytearray(max(SEGMENT_BYTES, usize))
        elif len(buf) < usize:
            buf.extend(bytes(usize - len(buf)))
        return Segment(buf, None, buf, self._pool, self._lock)

    def seal(self) -> None:
        if self.segment is not None:
            self.segment.seal()
            self.segment = None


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
    """Prepares (`prepare`) the chunks of mapped MCAP `buf` from byte `start` on in a
    background thread; `take(body, end)` gives the one whose body is at `body`, from the
    thread if it has it, else prepared in the caller's thread. `done(chunk)` lets go of its
    payload (its segment goes back to the pool once nothing in it is held); `close()` stops
    the thread (idempotent)."""

    def __init__(self, buf, size: int, start: int, verify_crc: bool, depth: int = DEPTH,
                 shared: tuple = ()):
        """`shared`: buffers (say shared memory that another process reads) to place the
        chunks in, instead of a pool of SEGMENTS buffers of its own. A segment then comes
        back only when its chunks are done: the read-ahead waits for it, however long."""
        self._buf, self._size, self._verify = buf, size, verify_crc
        self._ready: queue.Queue = queue.Queue(maxsize=depth)
        n = len(shared) or SEGMENTS
        self._free: queue.Queue = queue.Queue(maxsize=n)      # pool tokens (see _Filler)
        for k in range(n):
            self._free.put(k if shared else None)
        self._patient = bool(shared)
        lock = threading.Lock()
        self._fill_thread = _Filler(self._free, lock, self._wait_segment, tuple(shared))
        self._fill_caller = _Filler(self._free, lock, self._wait_segment if shared
                                    else self._segment_now, tuple(shared))
        self._codecs: dict = {}            # the caller's (the thread has its own)
        self._stop = threading.Event()
        self._ended = False                # the thread will give nothing more
        self._starved = False              # the thread waits for a segment
        self._thread = threading.Thread(target=self._run, args=(start,), name='mcap-inflate',
                                        daemon=True)
        if READ_AHEAD:
            self._thread.start()
        else:
            self._ended = True

    # -------------------------------------------------- the walk's side

    def take(self, body: int, end: int) -> Chunk:
        file_pos = body - 9
        while not self._ended:
            try:
                item = self._ready.get(timeout=0.5)
            except queue.Empty:
                if self._starved and not self._patient:
                    _offer(self._free, None)   # a segment held on some path: no deadlock
                continue
            if item is None:
                self._ended = True
                break
            if item.file_pos == file_pos:
                return item
            self.done(item)                # not the one asked for: the walks disagree
            if item.file_pos > file_pos:
                break
        return prepare(self._buf, body, end, self._verify, self._codecs, self._fill_caller)

    @staticmethod
    def done(chunk: Chunk) -> None:
        """Lets go of `chunk`'s payload (idempotent). Its segment is reused once nothing in
        it is held, unless something still views it (say an array in the traceback of an
        error): then a fresh buffer takes its place."""
        if chunk.payload is not None:
            try:
                chunk.payload.release()
            except BufferError:
                pass
            chunk.payload = None
        if chunk.segment is not None:
            chunk.segment.drop()
            chunk.segment = None

    def _segment_now(self):
        try:
            return self._free.get_nowait()
        except queue.Empty:
            return None

    def _wait_segment(self):
        self._starved = True
        try:
            while not self._stop.is_set():
                try:
                    return self._free.get(timeout=0.1)
                except queue.Empty:
                    pass
            return False
        finally:
            self._starved = False

    def close(self) -> None:
        self._stop.set()
        while self._thread.ident is not None and self._thread.is_alive():
            try:                           # unblock a thread waiting to put
                item = self._ready.get_nowait()
                if item is not None:
                    self.done(item)
            except queue.Empty:
                pass
            self._thread.join(timeout=0.05)
        self._fill_caller.seal()
        self._ended = True

    # -------------------------------------------------- the thread

    def _run(self, p: int) -> None:
        buf, size, codecs = self._buf, self._size, {}
        try:
            while not self._stop.is_set() and p + 9 <= size:
                op = buf[p]
                length = _u64(buf, p + 1)[0]
                body, end = p + 9, p + 9 + length
                if end > size or op in (0, OP_DATA_END, OP_FOOTER):
                    break
                if op == OP_CHUNK:
                    try:
                        chunk = prepare(buf, body, end, self._verify, codecs,
                                        self._fill_thread)
                    except Exception:      # the walk meets it again and says what it is
                        break
                    if chunk is None or not self._put(chunk):
                        break
                elif op == OP_MESSAGE_INDEX and length > 4096:
                    # touch its pages here (crc32 releases the GIL): the walk reads them
                    # next, and a first touch of a mapped page costs it ~0.1 ms of fault
                    with memoryview(buf)[body:end] as index:
                        zlib.crc32(index)
                p = end
        except Exception:                  # a read-ahead gives up quietly: the walk goes on
            pass
        finally:
            self._fill_thread.seal()
            self._put(None)

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._ready.put(item, timeout=0.1)
                return True
            except queue.Full:
                pass
        if item is not None:
            self.done(item)
        return False


__all__ = ['Chunk', 'Segment', 'Inflater', 'prepare', 'decompressor', 'chunk_header', 'DEPTH',
           'READ_AHEAD', 'SEGMENT_BYTES', 'SEGMENTS']
