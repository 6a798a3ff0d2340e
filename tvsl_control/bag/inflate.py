"""Chunk payloads of an MCAP file: decompression and CRC check, ahead of the walk.

A bag from ``ros2 bag record -s mcap`` has zstd chunks of 768 KiB (rosbag2 uses
``mcap::McapWriterOptions``' defaults): decompressing them and checking their CRC costs about as
much CPU as the whole vectorised decode. Both run in C with the GIL released, so `Inflater`
does them in a background thread, a few chunks ahead of the record walk (mcap_file.McapFile)
that consumes them, while the main thread parses the chunks before: on two cores the
decompression is off the critical path. One decompressor object is reused, and it
decompresses into a small pool of reused buffers (no allocation per chunk); the walk copies
each payload into its window's arena and gives the buffer back.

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

from .errors import BagError

OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END, OP_FOOTER = 6, 7, 15, 2
MAGIC_SIZE = 8

#: Whether `McapFile` walks start an `Inflater` thread. Off, every chunk is prepared inline
#: by the same `prepare` (the benchmark's "before": one core does it all).
READ_AHEAD = True

#: Chunks prepared ahead of the walk: enough to ride out the scheduling jitter of a shared
#: machine, few enough that the read-ahead holds a few MB (768 KiB uncompressed each).
DEPTH = 8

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
    """Where one chunk's records are: ``payload`` (its decompressed records, a view of a
    pool buffer) or, uncompressed, ``data_start`` / ``data_end`` in the file; ``crc_ok``."""

    __slots__ = ('file_pos', 'usize', 'compression', 'data_start', 'data_end', 'payload',
                 'buffer', 'pooled', 'crc_ok')

    def __init__(self, file_pos, usize, compression, data_start, data_end):
        self.file_pos, self.usize, self.compression = file_pos, usize, compression
        self.data_start, self.data_end = data_start, data_end
        self.payload: Optional[memoryview] = None
        self.buffer: Optional[bytearray] = None
        self.pooled = False                # holds one of an Inflater's pool tokens
        self.crc_ok = True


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


def prepare(buf, body: int, end: int, verify_crc: bool, into: dict,
            buffer: Optional[bytearray] = None) -> Chunk:
    """Header, payload and CRC verdict of the chunk whose body is at `body`. `into` caches
    one decompressor per codec; `buffer` is reused for the payload (grown if needed).
    Raises ValueError / struct.error for a malformed record, BagError for a codec."""
    c = chunk_header(buf, body, end)
    crc = _u32(buf, body + 24)[0]
    with memoryview(buf)[c.data_start:c.data_end] as src:
        if c.compression:
            codec = into.get(c.compression)
            if codec is None:
                codec = into[c.compression] = decompressor(c.compression)
            if buffer is None:
                buffer = bytearray(c.usize)
            elif len(buffer) < c.usize:
                buffer.extend(bytes(c.usize - len(buffer)))
            dst = memoryview(buffer)[:c.usize]
            try:
                n = codec(src, dst)
            except Exception as exc:       # each codec has its own error type
                dst.release()
                raise ValueError(f'{c.compression} payload does not decompress '
                                 f'({type(exc).__name__}: {exc})') from None
            if n != c.usize:
                dst.release()
                raise ValueError('decompressed size mismatch')
            c.payload = dst
            data = dst
        else:
            data = src
        if verify_crc and crc:
            c.crc_ok = zlib.crc32(data) == crc
    c.buffer = buffer
    return c


class Inflater:
    """Prepares (`prepare`) the chunks of mapped MCAP `buf` from byte `start` on in a
    background thread; `take(body, end)` gives the one whose body is at `body`, from the
    thread if it has it, else prepared in the caller's thread. `done(chunk)` returns its
    buffer to the pool; `close()` stops the thread (idempotent)."""

    def __init__(self, buf, size: int, start: int, verify_crc: bool, depth: int = DEPTH):
        self._buf, self._size, self._verify = buf, size, verify_crc
        self._ready: queue.Queue = queue.Queue(maxsize=depth)
        # depth in the queue, one being filled, two held by the walk (the chunk whose
        # message indexes it is reading and the next)
        self._free: queue.Queue = queue.Queue()
        for _ in range(depth + 3):
            self._free.put(None)
        self._codecs: dict = {}            # the caller's (the thread has its own)
        self._stop = threading.Event()
        self._ended = False                # the thread will give nothing more
        self._starved = False              # the thread waits for a buffer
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
                if self._starved:          # a token lost on some path: never a deadlock
                    self._free.put(None)
                continue
            if item is None:
                self._ended = True
                break
            if item.file_pos == file_pos:
                return item
            self.done(item)                # not the one asked for: the walks disagree
            if item.file_pos > file_pos:
                break
        try:
            buffer, pooled = self._free.get_nowait(), True
        except queue.Empty:
            buffer, pooled = None, False
        try:
            chunk = prepare(self._buf, body, end, self._verify, self._codecs, buffer)
        except BaseException:
            if pooled:
                self._free.put(buffer)
            raise
        chunk.pooled = pooled
        return chunk

    def done(self, chunk: Chunk) -> None:
        """Gives `chunk`'s buffer back to the pool (a fresh one if something still views it,
        say an array in the traceback of an error)."""
        buffer, chunk.buffer = chunk.buffer, None
        if chunk.payload is not None:
            try:
                chunk.payload.release()
            except BufferError:
                buffer = None
            chunk.payload = None
        if chunk.pooled:
            chunk.pooled = False
            self._free.put(buffer)

    def close(self) -> None:
        self._stop.set()
        while self._thread.ident is not None and self._thread.is_alive():
            try:                           # unblock a thread waiting to put or for a buffer
                item = self._ready.get_nowait()
                if item is not None:
                    self.done(item)
            except queue.Empty:
                pass
            self._free.put(None)
            self._thread.join(timeout=0.05)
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
                    self._starved = True
                    buffer = self._free.get()
                    self._starved = False
                    if self._stop.is_set():
                        break
                    try:
                        chunk = prepare(buf, body, end, self._verify, codecs, buffer)
                    except Exception:      # the walk meets it again and says what it is
                        self._free.put(buffer)
                        break
                    chunk.pooled = True
                    if not self._put(chunk):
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


__all__ = ['Chunk', 'Inflater', 'prepare', 'decompressor', 'chunk_header', 'DEPTH',
           'READ_AHEAD']
