"""BagWriter: a rosbag2-compatible (Jazzy, storage ``mcap``) bag directory.

The directory holds ``<dirname>_0.mcap`` and ``metadata.yaml``. The MCAP file has profile
``ros2``, one schema per type (encoding ``ros2msg``, the full definition text rosbag2 would
write, see definitions.py), one channel per topic (message encoding ``cdr``, metadata
``offered_qos_profiles`` and ``topic_type_hash`` as rosbag2's MCAP plugin writes them),
uncompressed chunks with message indexes, and at finish a ``rosbag2`` metadata record
(``serialized_metadata``) and the summary section. The records are the mcap library's
(``mcap.writer.Writer``): this class decides when a chunk closes and keeps the counts.

Crash safety: the open chunk is closed, written and flushed to the OS at least every
``flush_period_s`` of wall time (a background thread watches it even when no message
arrives), and metadata.yaml is rewritten atomically after every chunk with the counts of
what is on disk. A process killed with SIGKILL therefore leaves a bag whose .mcap lacks only
its summary and at most the last ``flush_period_s`` of messages; reader.py and any streaming
MCAP reader read it.
"""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Optional, Union

from mcap.writer import CompressionType, Writer

from . import definitions, metadata
from .errors import BagError

DEFAULT_CHUNK_SIZE = 768 * 1024  # the MCAP C++ writer's default, which rosbag2 uses
_TIME_END = 1 << 64              # MCAP times are uint64 nanoseconds
_MESSAGE_RECORD = 31             # bytes of a message record besides its data


class BagWriter:
    """Writes one bag directory. Use as a context manager or call finish()."""

    def __init__(self, directory: Union[str, os.PathLike], *, overwrite: bool = False,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, flush_period_s: float = 1.0,
                 custom_data: Optional[dict] = None):
        if chunk_size <= 0:
            raise BagError(f'chunk_size must be positive, got {chunk_size}')
        if not flush_period_s > 0:
            raise BagError(f'flush_period_s must be positive, got {flush_period_s}')
        self.directory = Path(directory).absolute()
        name = self.directory.name
        if not name or name in ('.', '..'):
            raise BagError(f'{directory}: not a usable bag directory name')
        self.relative_file = f'{name}_0.mcap'
        self.path = self.directory / self.relative_file
        self._prepare_directory(overwrite)
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self.custom_data = dict(custom_data or {})

        self._lock = threading.RLock()
        self._topics: dict[str, dict] = {}        # name -> topic record (insertion order)
        self._schemas: dict[str, int] = {}        # type -> schema id
        self._chunk_opened_at: Optional[float] = None
        self._chunk_bytes = 0                     # message records in the open chunk
        self._chunk_times: Optional[list] = None  # [least, greatest] log time, open chunk
        self._written_times: Optional[tuple] = None   # the same over the chunks on disk
        self._finished = False

        self._stream = open(self.path, 'xb')
        try:
            # chunks close when this class says (chunk_size, flush_period_s): never by itself
            self._mcap = Writer(self._stream, chunk_size=1 << 62,
                                compression=CompressionType.NONE)
            self._mcap.start(profile='ros2', library='tvsl_control 0.1.0')
            self._stream.flush()
            self._write_metadata()
        except BaseException:
            self._stream.close()
            raise
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name='bag-flusher',
                                         daemon=True)
        self._flusher.start()

    # ------------------------------------------------------------ set-up

    def _prepare_directory(self, overwrite: bool) -> None:
        d = self.directory
        if d.exists() and not d.is_dir():
            raise BagError(f'{d} exists and is not a directory')
        if d.is_dir():
            existing = [p for p in d.iterdir()]
            if existing and not overwrite:
                raise BagError(f'{d} already exists and is not empty '
                               '(choose another output or set overwrite)')
            for p in existing:
                # Only what a bag consists of is removed; nothing outside the directory.
                if p.is_file() and (p.name == metadata.METADATA_FILE or p.suffix == '.mcap'
                                    or p.name.endswith('.yaml.tmp')):
                    p.unlink()
            if self.path.exists():
                raise BagError(f'{self.path} exists and is not a file that can be replaced')
        else:
            try:
                d.mkdir(parents=True)
            except OSError as exc:
                raise BagError(f'cannot create {d}: {exc.strerror}') from None

    # ------------------------------------------------------------ API

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.finish()

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def topics(self) -> dict:
        """name -> {'type', 'message_count', ...} of what was written so far."""
        with self._lock:
            return {name: {'type': t['type'], 'message_count': t['count'] + t['pending']}
                    for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        with self._lock:
            return sum(t['count'] + t['pending'] for t in self._topics.values())

    def add_topic(self, name: str, type_name: str, offered_qos_profiles: str = '',
                  *, type_description_hash: Optional[str] = None,
                  serialization_format: str = 'cdr') -> None:
        """Registers a topic (once); offered_qos_profiles is rosbag2's YAML string."""
        if not name or not name.startswith('/'):
            raise BagError(f'topic name must be absolute (start with /): {name!r}')
        profiles = metadata.parse_qos_profiles(offered_qos_profiles)
        with self._lock:
            self._check_open()
            if name in self._topics:
                if self._topics[name]['type'] != type_name:
                    raise BagError(f'topic {name} already added with type '
                                   f'{self._topics[name]["type"]}, not {type_name}')
                return
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                encoding, text = definitions.message_definition(type_name)
                schema_id = self._mcap.register_schema(type_name, encoding, text.encode())
                self._schemas[type_name] = schema_id
            if type_description_hash is None:
                type_description_hash = definitions.type_description_hash(type_name)
            channel_id = self._mcap.register_channel(
                name, serialization_format, schema_id,
                {'offered_qos_profiles': metadata.qos_profiles_yaml(profiles),
                 'topic_type_hash': type_description_hash})
            self._topics[name] = {
                'name': name, 'type': type_name, 'channel': channel_id,
                'serialization_format': serialization_format,
                'offered_qos_profiles': profiles,
                'type_description_hash': type_description_hash,
                'count': 0, 'pending': 0, 'sequence': 0,
            }

    def write(self, topic: str, serialized_cdr: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Appends one serialized message; times in ns since the epoch."""
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if not 0 <= log_time_ns < _TIME_END or not 0 <= publish_time_ns < _TIME_END:
            raise BagError(f'log and publish times must be in [0, 2**64) ns (MCAP uint64), '
                           f'got {log_time_ns}, {publish_time_ns}')
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagError(f'write to unknown topic {topic} (add_topic first)')
            t['sequence'] += 1
            self._mcap.add_message(
                t['channel'], log_time_ns, bytes(serialized_cdr), publish_time_ns,
                t['sequence'] & 0xFFFFFFFF)
            t['pending'] += 1
            self._chunk_bytes += _MESSAGE_RECORD + len(serialized_cdr)
            times = self._chunk_times
            if times is None:
                self._chunk_times = [log_time_ns, log_time_ns]
            elif log_time_ns < times[0]:
                times[0] = log_time_ns
            elif log_time_ns > times[1]:
                times[1] = log_time_ns
            if self._chunk_opened_at is None:
                self._chunk_opened_at = time.monotonic()
            if self._chunk_bytes >= self.chunk_size:
                self._close_chunk()

    def flush(self) -> None:
        """Closes the open chunk now and updates metadata.yaml."""
        with self._lock:
            if not self._finished:
                self._close_chunk()

    def finish(self) -> None:
        """Writes the last chunk, the summary and metadata.yaml; safe to call twice."""
        with self._lock:
            if self._finished:
                return
            self._finished = True
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        with self._lock:
            try:
                self._close_chunk(write_meta=False)
                info = self._metadata_info()
                self._mcap.add_metadata(
                    'rosbag2', {'serialized_metadata': metadata.dump_yaml(info)})
                self._mcap.finish()
                self._stream.flush()
                os.fsync(self._stream.fileno())
            finally:
                self._stream.close()
            metadata.write_metadata(self.directory, self._metadata_info())

    # ------------------------------------------------------------ internals

    def _check_open(self) -> None:
        if self._finished:
            raise BagError(f'{self.directory}: bag already finished')

    def _close_chunk(self, write_meta: bool = True) -> None:
        if self._chunk_opened_at is None:
            return
        self._mcap.flush()          # writes the chunk + message indexes, flushes the file
        lo, hi = self._chunk_times
        w = self._written_times
        self._written_times = (lo, hi) if w is None else (min(w[0], lo), max(w[1], hi))
        self._chunk_bytes, self._chunk_times = 0, None
        for t in self._topics.values():
            t['count'] += t['pending']
            t['pending'] = 0
        self._chunk_opened_at = None
        if write_meta:
            self._write_metadata()

    def _metadata_info(self) -> dict:
        topics = [{
            'name': t['name'], 'type': t['type'],
            'serialization_format': t['serialization_format'],
            'offered_qos_profiles': t['offered_qos_profiles'],
            'type_description_hash': t['type_description_hash'],
            'message_count': t['count'],
        } for t in self._topics.values()]
        start_ns, end_ns = self._written_times or (None, None)   # messages on disk
        return metadata.build_metadata(relative_file=self.relative_file, topics=topics,
                                       start_ns=start_ns, end_ns=end_ns,
                                       custom_data=self.custom_data)

    def _write_metadata(self) -> None:
        metadata.write_metadata(self.directory, self._metadata_info())

    def _flush_loop(self) -> None:
        tick = min(0.05, self.flush_period_s / 10.0)
        while not self._stop.wait(tick):
            with self._lock:
                if self._finished:
                    return
                opened = self._chunk_opened_at
                if opened is not None and time.monotonic() - opened >= self.flush_period_s:
                    try:
                        self._close_chunk()
                    except Exception:   # a full disk must not kill the thread silently
                        pass
