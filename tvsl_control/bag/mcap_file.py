"""The MCAP record walk: message positions, schemas and channels of one .mcap file.

`McapFile` indexes every message of a file without decoding it: top-level MCAP records are
walked once, chunks are located (their payloads decompressed and CRC-checked by
`inflate.Inflater`), and the message positions inside each
chunk are taken from the chunk's message-index records (vectorised), with only the gaps
between indexed messages (schemas, channels, unindexed messages) parsed record by record. No
summary section is needed, so a file whose writer was killed reads up to its last complete
chunk; a cut record at the end is ignored. `windows` cuts the walk into consecutive `Window`s
of whole chunks, for reading a file of any size in bounded memory.

Positions address one byte arena: the mapped file, or, for messages of compressed chunks,
their decompressed records (addressed from the file's size on while walking): all of them
copied one after another for the whole-file index, one inflater segment per window for the
streaming reader.
"""
from __future__ import annotations

import mmap
import struct
from pathlib import Path
from typing import Callable, Iterator, NamedTuple, Optional

import numpy as np

from ..wire.cdr import block as _block, column as _column
from . import inflate as _inflate
from .errors import BagError

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_DATA_END = 7, 15
_KNOWN_OPS = set(range(1, 16))

_RELEASE_BYTES = 64 << 20     # drop mapped file pages from this process every so many bytes
_PAGE = mmap.PAGESIZE

_u16 = struct.Struct('<H').unpack_from
_u32 = struct.Struct('<I').unpack_from
_u64 = struct.Struct('<Q').unpack_from


class Headers(NamedTuple):
    """The message records of one chunk (or of a run of chunks), in file order: record
    position (arena address), record length, channel id and log time, gathered together in
    one pass over the records' first 23 bytes."""
    pos: np.ndarray           # int64
    length: np.ndarray        # int64, the record's length field (body bytes)
    channel: np.ndarray       # uint16
    log_time: np.ndarray      # int64 [ns]

    @staticmethod
    def of(u8: np.ndarray, rel: np.ndarray, base: int) -> 'Headers':
        """The headers of the message records at `rel` of `u8` (arena addresses rel + base):
        [opcode u8, length u64, channel u16, sequence u32, log time u64]. Raises ValueError if
        one is not a message record (the caller knows that 31 bytes are there)."""
        blk = _block(u8, rel, 23)
        if not np.all(blk[:, 0] == OP_MESSAGE):
            raise ValueError('not a message record')
        return Headers(rel + base, _column(blk, 1, '<u8').astype(np.int64),
                       _column(blk, 9, '<u2'), _column(blk, 15, '<u8').astype(np.int64))

    @staticmethod
    def join(parts: list) -> 'Headers':
        if not parts:
            return Headers(np.zeros(0, np.int64), np.zeros(0, np.int64),
                           np.zeros(0, np.uint16), np.zeros(0, np.int64))
        if len(parts) == 1:
            return parts[0]
        return Headers(*(np.concatenate([h[k] for h in parts]) for k in range(4)))

    def take(self, order: np.ndarray) -> 'Headers':
        return Headers(*(a[order] for a in self))


_LONE_BATCH = 4096   # top-level messages yielded at most together (a window's bound)


def _lone_headers(lone: list) -> Headers:
    """`Headers` of top-level message records given as (position, length, channel, log
    time) tuples, parsed one by one (they are not in chunks: no message index)."""
    pos, length, channel, log_time = zip(*lone)
    return Headers(np.array(pos, np.int64), np.array(length, np.int64),
                   np.array(channel, np.uint16),
                   np.array(log_time, np.uint64).astype(np.int64))


def _string(buf, p: int, end: int) -> tuple[str, int]:
    if p + 4 > end:
        raise ValueError('string past record end')
    n = _u32(buf, p)[0]
    q = p + 4 + n
    if q > end:
        raise ValueError('string past record end')
    return bytes(buf[p + 4:q]).decode('utf-8'), q


class Arena:
    """The decompressed chunks of a whole file, one after another in one buffer (the
    whole-file index; the streaming reader reads them in the inflater's segments instead)."""

    def __init__(self):
        self.buf = bytearray()
        self.used = 0

    def __len__(self) -> int:
        return self.used

    def append(self, data) -> None:
        n = self.used + len(data)
        if n > len(self.buf):
            self.buf.extend(bytes(max(n - len(self.buf), len(self.buf))))   # doubles
        self.buf[self.used:n] = data
        self.used = n

    def array(self) -> np.ndarray:
        return np.frombuffer(self.buf, dtype=np.uint8, count=self.used)


class McapFile:
    """Message positions, channels and schemas of one .mcap file."""

    def __init__(self, path: Path, verify_crc: bool = True, index: bool = True):
        self.path = path
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, tuple[str, str, int, dict]] = {}
        self.complete = False       # DataEnd (so a summary) reached
        self.truncated = False      # a record was cut
        self.profile = ''
        try:
            size = path.stat().st_size
        except OSError as exc:
            raise BagError(f'{path}: {exc.strerror}') from None
        if size < len(MAGIC) + 9:
            raise BagError(f'{path}: empty or truncated to nothing ({size} bytes)')
        with open(path, 'rb') as handle:
            self._mmap = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
        buf = self._mmap
        if buf[:len(MAGIC)] != MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic)')
        self.size = size
        self._inflater: Optional[_inflate.Inflater] = None
        self._extra = extra = Arena()       # decompressed chunks, addressed after the file
        if not index:                       # streaming: `windows` walks it
            self.arena = buf
            return
        heads = Headers.join([h for h, _ in self._walk(verify_crc)])
        self._extra = None                  # copied into the arena below, or never used
        pos = heads.pos
        if extra and len(pos) and int(pos.min()) >= size:
            # every message is in a compressed chunk (a rosbag2 zstd bag): the decompressed
            # records are the arena, without a copy of the file in front of them
            self.arena = extra.buf
            pos -= size
            self._close_map()
        elif extra:
            arena = bytearray(buf)
            arena += extra.array()
            self.arena = bytes(arena)
            self._close_map()
        else:
            self.arena = buf
        self.u8 = np.frombuffer(self.arena, dtype=np.uint8)
        if self.arena is extra.buf:
            self.u8 = self.u8[:len(extra)]
        self._index_messages(heads)

    def _close_map(self) -> None:
        try:
            self._mmap.close()
        except BufferError:
            pass
        self._mmap = None

    # -------------------------------------------------- top level

    def _walk(self, verify_crc: bool) -> Iterator[tuple]:
        """(message `Headers`, the `inflate.Chunk` they are in or None), chunk by chunk in
        file order (a chunk's once its message indexes are read). With an arena
        (``self._extra``, the whole-file index) compressed chunks are copied into it and
        addressed from ``self.size`` on, and each chunk is done when yielded. Without one
        (the streaming reader) they stay in their inflater segment, addressed from
        ``self.size`` on within it, and the caller calls ``self._inflater.done`` on each chunk
        once nothing reads it."""
        buf, size = self._mmap, self.size
        p = len(MAGIC)
        self._inflater = _inflate.Inflater(buf, size, p, verify_crc)
        try:
            yield from self._records(buf, size, p, verify_crc)
        finally:
            self._stop_inflater()

    def _stop_inflater(self) -> None:
        if self._inflater is not None:
            self._inflater.close()
            self._inflater = None

    def _records(self, buf, size: int, p: int, verify_crc: bool) -> Iterator[Headers]:
        released = 0
        first = True
        last_chunk: Optional[dict] = None
        lone: list = []        # top-level messages in a row: yielded together, in file order
        while True:
            if p + 9 > size:
                self.truncated = p != size
                break
            op = buf[p]
            length = _u64(buf, p + 1)[0]
            body = p + 9
            end = body + length
            if end > size:
                self.truncated = True
                break
            if op == 0:
                # zero fill after a crash (allocated but never written): end of data
                self.truncated = True
                break
            if op not in _KNOWN_OPS and op < 0x80:
                raise BagError(f'{self.path}: corrupt data at byte {p} (opcode {op:#x})')
            if lone and (op != OP_MESSAGE or len(lone) >= _LONE_BATCH):
                yield _lone_headers(lone), None
                lone = []
            try:
                if first:
                    if op != OP_HEADER:
                        raise BagError(f'{self.path}: corrupt (first record is not a header)')
                    self.profile, _ = _string(buf, body, end)
                    first = False
                elif op == OP_CHUNK:
                    if last_chunk is not None:
                        yield self._chunk_messages(last_chunk)
                    last_chunk = self._chunk(buf, body, end, size, self._extra)
                elif op == OP_MESSAGE_INDEX:
                    if last_chunk is not None:
                        channel = _u16(buf, body)[0]
                        n = _u32(buf, body + 2)[0]
                        if body + 6 + n > end or n % 16:
                            raise ValueError('bad message index')
                        pairs = np.frombuffer(buf, dtype='<u8', count=n // 8, offset=body + 6)
                        last_chunk['index'].append((channel, pairs[1::2].astype(np.int64)))
                elif op == OP_SCHEMA:
                    self._schema(buf, body, end)
                elif op == OP_CHANNEL:
                    self._channel(buf, body, end)
                elif op == OP_MESSAGE:
                    if last_chunk is not None:   # its indexes are complete: keep file order
                        yield self._chunk_messages(last_chunk)
                        last_chunk = None
                    if length < 22:
                        raise ValueError('short message record')
                    lone.append((p, length, _u16(buf, body)[0], _u64(buf, body + 6)[0]))
                elif op in (OP_DATA_END, OP_FOOTER):
                    self.complete = op == OP_DATA_END
                    break
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                raise BagError(f'{self.path}: corrupt record at byte {p} ({exc})') from None
            p = end
            if p - released >= _RELEASE_BYTES:
                self.release(released, p)
                released = p
        if first:
            raise BagError(f'{self.path}: truncated to nothing (no complete header)')
        if lone:
            yield _lone_headers(lone), None
        if last_chunk is not None:
            yield self._chunk_messages(last_chunk)

    def _schema(self, buf, body: int, end: int) -> None:
        sid = _u16(buf, body)[0]
        name, q = _string(buf, body + 2, end)
        encoding, q = _string(buf, q, end)
        n = _u32(buf, q)[0]
        if q + 4 + n > end:
            raise ValueError('schema data past record end')
        self.schemas[sid] = (name, encoding, bytes(buf[q + 4:q + 4 + n]))

    def _channel(self, buf, body: int, end: int) -> None:
        cid, sid = struct.unpack_from('<HH', buf, body)
        topic, q = _string(buf, body + 4, end)
        encoding, q = _string(buf, q, end)
        n = _u32(buf, q)[0]
        q += 4
        mend = q + n
        if mend > end:
            raise ValueError('channel metadata past record end')
        meta = {}
        while q < mend:
            key, q = _string(buf, q, mend)
            value, q = _string(buf, q, mend)
            meta[key] = value
        self.channels[cid] = (topic, encoding, sid, meta)

    def _chunk(self, buf, body: int, end: int, size: int, extra: Optional[Arena]) -> dict:
        c = self._inflater.take(body, end)
        if not c.crc_ok:
            self._inflater.done(c)
            raise BagError(f'{self.path}: corrupt chunk at byte {body - 9} (CRC mismatch)')
        if c.compression:
            # the payload is in an inflater segment: copied into the file's arena now (whole
            # file) or read there (streaming); scanned for messages once its message indexes
            # are read
            if extra is not None:
                data_start = size + len(extra)
                extra.append(c.payload)
            else:
                data_start = size + c.offset
            return {'start': data_start, 'end': data_start + c.usize, 'index': [],
                    'raw': c.payload, 'source': None, 'file_pos': body - 9, 'inflated': c}
        return {'start': c.data_start, 'end': c.data_end, 'index': [], 'raw': None,
                'source': buf, 'file_pos': body - 9, 'inflated': c}

    # -------------------------------------------------- inside chunks

    def _chunk_messages(self, chunk: dict) -> tuple:
        """(the message records of one chunk, positions in arena addresses; its
        `inflate.Chunk`), done here unless the streaming reader still reads it."""
        c = chunk['inflated']
        still_read = self._extra is None
        try:
            return self._positions(chunk), c
        except BaseException:
            still_read = False
            raise
        finally:
            if not still_read and self._inflater is not None:
                self._inflater.done(c)

    def _positions(self, chunk: dict) -> Headers:
        start, end = chunk['start'], chunk['end']
        if chunk['raw'] is not None:
            local, base = chunk['raw'], start
        else:
            local, base = chunk['source'], 0
        u8 = np.frombuffer(local, dtype=np.uint8)
        try:
            offsets = (np.concatenate([off for _, off in chunk['index']])
                       if chunk['index'] else np.zeros(0, np.int64))
            # offsets past the chunk (or past 2**63, negative here) would overflow below
            if len(offsets) and (offsets.min() < 0 or offsets.max() > end - start):
                raise ValueError
            indexed = offsets + start
            if len(indexed):
                indexed = np.sort(indexed, kind='stable')   # a few sorted runs: merged fast
                if np.any(indexed[1:] == indexed[:-1]):
                    indexed = np.unique(indexed)
                rel = indexed - base
                if rel[0] < start - base or rel[-1] + 31 > end - base:
                    raise ValueError
                heads = Headers.of(u8, rel, base)
                lengths = heads.length
                if np.any(lengths < 22):
                    raise ValueError
                ends = indexed + 9 + lengths
                if ends[-1] > end or np.any(ends[:-1] > indexed[1:]):
                    raise ValueError
                gap_starts = np.concatenate(([start], ends))
                gap_ends = np.concatenate((indexed, [end]))
            else:
                raise ValueError
        except ValueError:
            heads = Headers.join([])
            gap_starts = np.array([start])
            gap_ends = np.array([end])
        found: list[int] = []
        for g in np.nonzero(gap_ends > gap_starts)[0]:
            self._scan(local, base, int(gap_starts[g]), int(gap_ends[g]), found, chunk)
        if found:
            more = Headers.of(u8, np.array(found, dtype=np.int64) - base, base)
            heads = Headers.join([heads, more])
            heads = heads.take(np.argsort(heads.pos, kind='stable'))
        return heads

    def _scan(self, local, base: int, p: int, end: int, found: list, chunk: dict) -> None:
        """Parses records in [p, end) (arena addresses) of one chunk, one by one."""
        while p < end:
            q = p - base
            if p + 9 > end:
                raise BagError(f'{self.path}: corrupt chunk at byte {chunk["file_pos"]}')
            op = local[q]
            length = _u64(local, q + 1)[0]
            rec_end = p + 9 + length
            if rec_end > end:
                raise BagError(f'{self.path}: corrupt chunk at byte {chunk["file_pos"]}')
            try:
                if op == OP_MESSAGE:
                    if length < 22:
                        raise ValueError('short message record')
                    found.append(p)
                elif op == OP_SCHEMA:
                    self._schema(local, q + 9, rec_end - base)
                elif op == OP_CHANNEL:
                    self._channel(local, q + 9, rec_end - base)
                else:
                    raise ValueError(f'record {op:#x} inside a chunk')
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                raise BagError(f'{self.path}: corrupt chunk at byte {chunk["file_pos"]} '
                               f'({exc})') from None
            p = rec_end

    def _index_messages(self, heads: Headers) -> None:
        """The message columns from `heads` (whose positions address ``self.u8``)."""
        self.channel_ids = heads.channel
        self.log_time = heads.log_time
        self.data_len = heads.length - 22
        self.data_pos = heads.pos + 31
        present = np.nonzero(np.bincount(self.channel_ids))[0].tolist()
        unknown = set(present) - set(self.channels)
        if unknown:
            raise BagError(f'{self.path}: messages on undeclared channel(s) {sorted(unknown)}')

    def release(self, lo: int, hi: int) -> None:
        """Drop the mapped pages of bytes [lo, hi) from this process (MADV_DONTNEED). They
        stay in the page cache and come back on the next access, so this changes nothing but
        the resident size: without it, reading a bag maps all of it (2.4 GB for a 1-hour
        1 kHz pipeline bag) into the reader's RSS."""
        m = self._mmap
        if m is None or not hasattr(m, 'madvise') or not hasattr(mmap, 'MADV_DONTNEED'):
            return
        lo = max(0, int(lo)) // _PAGE * _PAGE
        hi = min(int(hi), len(m))
        if hi > lo:
            try:
                m.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
            except (OSError, ValueError):
                pass

    def release_span(self, pos: np.ndarray, width: int) -> None:
        """`release` the byte range spanned by records at sorted-ish positions `pos`."""
        if len(pos) and self._mmap is not None:
            self.release(int(pos.min()), int(pos.max()) + width)

    def data(self, i: int) -> bytes:
        a = int(self.data_pos[i])
        return bytes(self.arena[a:a + int(self.data_len[i])])

    def close(self) -> None:
        self._stop_inflater()
        self.u8 = None
        if isinstance(self.arena, mmap.mmap):
            try:
                self.arena.close()
            except BufferError:
                pass
        self.arena = None


class Window(McapFile):
    """The messages at positions `pos` of an open `McapFile`, indexed like a file of their
    own so that `Bag` decodes them with the same code. Shares the parent's schemas and
    channels; closing it leaves the parent open."""

    def __init__(self, parent: McapFile, heads: Headers, segment: Optional[_inflate.Segment]):
        self.path = parent.path
        self.schemas, self.channels = parent.schemas, parent.channels
        self.complete, self.truncated, self.profile = False, False, parent.profile
        if segment is None:             # uncompressed chunks: addresses are file offsets
            self._mmap, self.arena = parent._mmap, parent._mmap
            self.u8 = np.frombuffer(self.arena, dtype=np.uint8)
        else:                           # decompressed chunks: addresses from parent.size on
            self._mmap, self.arena = None, segment.buf
            self.u8 = segment.array()
            heads = heads._replace(pos=heads.pos - parent.size)
        self._index_messages(heads)

    def close(self) -> None:
        self.u8 = self.arena = self._mmap = None
        self.channel_ids = self.log_time = self.data_pos = self.data_len = None


def window_parts(f: McapFile, verify_crc: bool, window_messages: int,
                 keep: Optional[Callable[[dict], list]] = None) -> Iterator[tuple]:
    """`f`'s messages cut into consecutive windows of whole chunks, about `window_messages`
    each: (`Headers`, the inflater `Segment` they address or None for file addresses, the
    window's `inflate.Chunk`s). A window holds either file-addressed messages or decompressed
    ones of one segment (so a window also ends where a segment does), never both. Its
    chunks stay held (their segment is not refilled) until the caller lets go of them
    (`inflate.Inflater.done`). `keep(channels)` (the channel table so far) names the channel
    ids whose messages a window holds (default: all); the cut does not depend on it."""
    f._extra = None
    parts: list[Headers] = []
    chunks: list = []
    count = 0
    segment = None

    def flush():
        heads = Headers.join(parts)
        if keep is not None:
            heads = heads.take(np.flatnonzero(np.isin(heads.channel, keep(f.channels))))
        out = (heads, segment, list(chunks))
        parts.clear()
        chunks.clear()
        return out
    for heads, chunk in f._walk(verify_crc):
        seg = chunk.segment if chunk is not None else None
        if not len(heads.pos):
            if chunk is not None:
                _inflate.Inflater.done(chunk)
            continue
        if parts and seg is not segment:
            yield flush()
            count = 0
        segment = seg
        parts.append(heads)
        if chunk is not None:
            chunks.append(chunk)
        count += len(heads.pos)
        if count >= window_messages:
            # now, before the walk goes on to the next chunk
            yield flush()
            count = 0
    if parts:
        yield flush()


def windows(f: McapFile, verify_crc: bool, window_messages: int,
            keep: Optional[Callable[[dict], list]] = None) -> Iterator[Window]:
    """`window_parts` as `Window`s; a window's chunks are let go of once the consumer is
    back from it and has closed it."""
    for heads, segment, chunks in window_parts(f, verify_crc, window_messages, keep):
        try:
            yield Window(f, heads, segment)
        finally:
            for c in chunks:
                _inflate.Inflater.done(c)
