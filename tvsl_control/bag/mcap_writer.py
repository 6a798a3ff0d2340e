"""The MCAP records under `BagWriter`: header, schemas, channels, uncompressed chunks with
message indexes, metadata, and the summary (statistics, chunk and metadata indexes, summary
offsets, CRC), as the MCAP specification (https://mcap.dev/spec) lays them out.

Written here rather than with the mcap library's Writer because a recorder calls
`add_message` for every message it receives, next to the control loop when the nodes are
composed: packing one message record and two index numbers into the open chunk takes well
under a microsecond, the library's per-message record objects several (BagWriter.write 5.5 us
with them, 2.1 us without). The bags are read back by mcap's own reader, rosbags and
mcap-ros2-support in the tests.

Schemas and channels are written as top-level records when they are registered, so that they
precede, in the file, every chunk that holds a message of theirs (a reader of a bag cut short
by a crash meets them first); they are repeated in the summary.
"""
from __future__ import annotations

import struct
import zlib
from array import array
from typing import BinaryIO, Optional

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA = 7, 8, 11, 12
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 13, 14, 15

_MESSAGE = struct.Struct('<BQHIQQ').pack        # opcode, length, channel, seq, log, publish
_RECORD = struct.Struct('<BQ').pack
_U16, _U32, _U64 = (struct.Struct(f).pack for f in ('<H', '<I', '<Q'))
_TIMES = struct.Struct('<QQ').pack


def _string(s: str) -> bytes:
    b = s.encode('utf-8')
    return _U32(len(b)) + b


def _map(items: list) -> bytes:
    body = b''.join(items)
    return _U32(len(body)) + body


def _string_map(d: dict) -> bytes:
    return _map([_string(k) + _string(v) for k, v in d.items()])


def _record(op: int, body: bytes) -> bytes:
    return _RECORD(op, len(body)) + body


class McapWriter:
    """Writes one MCAP file to binary `stream` (which it does not close). Call `start`
    first; `flush` closes the open chunk (a chunk is written only when it holds messages);
    `finish` writes the summary and the closing magic."""

    def __init__(self, stream: BinaryIO):
        self._stream = stream
        self._offset = 0                    # bytes written so far: this file's position
        self._schemas: list[bytes] = []     # record bodies, ids 1, 2, ...
        self._channels: list[bytes] = []
        self._chunk = bytearray()           # the open chunk's records
        self._index: dict[int, array] = {}  # channel -> (log time, offset) pairs, this chunk
        self._chunk_start: Optional[int] = None
        self._chunk_end: Optional[int] = None
        self._counts: dict[int, int] = {}   # channel -> messages, all chunks
        self._start: Optional[int] = None
        self._end: Optional[int] = None
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    # ------------------------------------------------------------ records

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC + _record(OP_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        body = _U16(schema_id) + _string(name) + _string(encoding) + _U32(len(data)) + data
        self._schemas.append(body)
        self._write(_record(OP_SCHEMA, body))
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict) -> int:
        channel_id = len(self._channels) + 1
        body = (_U16(channel_id) + _U16(schema_id) + _string(topic) + _string(message_encoding)
                + _string_map(metadata))
        self._channels.append(body)
        self._counts[channel_id] = 0
        self._write(_record(OP_CHANNEL, body))
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """One message record into the open chunk (`channel_id` from `register_channel`)."""
        # packed first: a value that does not fit raises here and leaves nothing behind
        head = _MESSAGE(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                        publish_time)
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array('Q')
        index.append(log_time)
        index.append(len(chunk))
        chunk += head
        chunk += data
        self._counts[channel_id] += 1
        if self._chunk_start is None:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time

    @property
    def chunk_bytes(self) -> int:
        """Bytes of records in the open chunk."""
        return len(self._chunk)

    @property
    def written_times(self) -> Optional[tuple]:
        """(least, greatest) log time [ns] of the messages in written chunks (what a reader
        of the file finds now); None before the first chunk."""
        return None if self._start is None else (self._start, self._end)

    def flush(self) -> None:
        """Writes the open chunk and its message indexes, then flushes the stream."""
        self._close_chunk()
        self._stream.flush()

    def add_metadata(self, name: str, metadata: dict) -> None:
        record = _record(OP_METADATA, _string(name) + _string_map(metadata))
        self._metadata_indexes.append(_U64(self._offset) + _U64(len(record)) + _string(name))
        self._write(record)

    def _close_chunk(self) -> None:
        if not self._index:
            return
        records = self._chunk
        start, end = self._chunk_start, self._chunk_end
        chunk_offset = self._offset
        chunk = _record(OP_CHUNK, _TIMES(start, end) + _U64(len(records))
                        + _U32(zlib.crc32(records)) + _string('') + _U64(len(records))
                        + records)
        self._write(chunk)
        index_offsets, index_start = [], self._offset
        for channel_id, pairs in self._index.items():
            index_offsets.append(_U16(channel_id) + _U64(self._offset))
            self._write(_record(OP_MESSAGE_INDEX, _U16(channel_id) + _U32(8 * len(pairs))
                                + pairs.tobytes()))
        self._chunk_indexes.append(
            _TIMES(start, end) + _U64(chunk_offset) + _U64(len(chunk)) + _map(index_offsets)
            + _U64(self._offset - index_start) + _string('') + _U64(len(records))
            + _U64(len(records)))
        self._start = start if self._start is None else min(self._start, start)
        self._end = end if self._end is None else max(self._end, end)
        self._chunk = bytearray()
        self._index = {}
        self._chunk_start = self._chunk_end = None

    # ------------------------------------------------------------ summary

    def finish(self) -> None:
        """The last chunk, the data end, the summary section, the footer and the magic."""
        self._close_chunk()
        self._write(_record(OP_DATA_END, _U32(0)))
        summary_start = self._offset
        summary = bytearray()
        offsets = []

        def group(op: int, bodies: list) -> None:
            if not bodies:
                return
            at = summary_start + len(summary)
            for body in bodies:
                summary.extend(_record(op, body))
            offsets.append(_record(OP_SUMMARY_OFFSET, struct.pack(
                '<BQQ', op, at, summary_start + len(summary) - at)))

        n_messages = sum(self._counts.values())
        statistics = (_U64(n_messages) + _U16(len(self._schemas)) + _U32(len(self._channels))
                      + _U32(0) + _U32(len(self._metadata_indexes))
                      + _U32(len(self._chunk_indexes))
                      + _TIMES(self._start or 0, self._end or 0)
                      + _map([_U16(c) + _U64(n) for c, n in self._counts.items()]))
        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        group(OP_STATISTICS, [statistics])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + len(summary)
        for record in offsets:
            summary.extend(record)
        footer_head = _RECORD(OP_FOOTER, 20) + _U64(summary_start) + _U64(summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(bytes(summary) + footer_head + _U32(crc) + MAGIC)
        self._stream.flush()


__all__ = ['McapWriter', 'MAGIC']
