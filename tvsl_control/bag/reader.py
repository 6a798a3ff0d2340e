"""Fast, crash-tolerant reading of rosbag2 MCAP bags into numpy arrays.

``read_bag(directory)`` indexes every message of the bag without decoding it
(tvsl_control.bag.mcap_file walks the MCAP records, tvsl_control.bag.inflate decompresses
and checks the chunks); ``iter_windows`` gives the bag as consecutive windows of
whole chunks, in bounded memory. A bag whose writer was killed reads up to its last complete
chunk.

Typed accessors decode CDR without a per-message Python loop: the messages of one stream
share their CDR layout (same joint names, same array lengths), so one message is parsed as a
template, every message with the same length is compared with it on the bytes that define
the layout (string lengths and contents, sequence counts; never padding), and the numeric
fields of all matching messages are gathered with numpy at fixed offsets. Messages that do
not match start a new template (tvsl_control.wire owns each type's layout and this column
decoder; this module assembles the columns of a topic).

Accessors:
  * sensor_msgs/msg/JointState      -> JointStates(stamp, log_time, names, position, velocity,
                                                   effort, stamp_ns, log_time_ns)
  * std_msgs/msg/Float64MultiArray  -> Float64MultiArrays(log_time, data, log_time_ns)
  * rosgraph_msgs/msg/Clock         -> ClockTimes(time, log_time, time_ns, log_time_ns)
Times in seconds are float64; the *_ns fields are int64 nanoseconds. Rows are in log-time
order. Joint columns follow ``names`` (first appearance order); a joint or array a message
does not carry (e.g. an empty effort) is NaN.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple, Optional, Union

import numpy as np

from ..wire import clock as _clock, float64_multi_array as _fma, joint_state as _js
from ..wire.cdr import DecodeError
from . import metadata as _metadata
from .errors import BagError
from .mcap_file import McapFile as _McapFile, windows as _windows

JOINT_STATE = _js.TYPE
FLOAT64_MULTI_ARRAY = _fma.TYPE
CLOCK = _clock.TYPE

# ============================================================== public data types

class Record(NamedTuple):
    """One serialized message, as bag_play needs it."""
    topic: str
    type: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type: str
    count: int
    serialization_format: str = 'cdr'
    offered_qos_profiles: str = ''
    type_description_hash: str = ''


@dataclass(frozen=True)
class JointStates:
    stamp: np.ndarray          # (N,) header.stamp [s]
    log_time: np.ndarray       # (N,) receive time [s]
    names: tuple
    position: np.ndarray       # (N, n)
    velocity: np.ndarray       # (N, n)
    effort: np.ndarray         # (N, n)
    stamp_ns: np.ndarray       # (N,) int64
    log_time_ns: np.ndarray    # (N,) int64

    def __len__(self) -> int:
        return len(self.log_time)


@dataclass(frozen=True)
class Float64MultiArrays:
    log_time: np.ndarray       # (N,) [s]
    data: np.ndarray           # (N, m); NaN-padded if lengths differ
    log_time_ns: np.ndarray

    def __len__(self) -> int:
        return len(self.log_time)


@dataclass(frozen=True)
class ClockTimes:
    time: np.ndarray           # (N,) clock value [s]
    log_time: np.ndarray       # (N,) [s]
    time_ns: np.ndarray
    log_time_ns: np.ndarray

    def __len__(self) -> int:
        return len(self.log_time)


# ============================================================== CDR columns

def _decode_stream(f: _McapFile, idx: np.ndarray, decode_column: Callable, topic: str) -> list:
    """Groups of equal CDR layout among messages `idx` of file `f`, with their field values
    (`decode_column`: one of tvsl_control.wire's, which owns each type's layout)."""
    try:
        return decode_column(f.u8, f.data_pos[idx], f.data_len[idx], f.release_span)
    except DecodeError as exc:
        raise BagError(f'{f.path}: a message on {topic} does not decode ({exc})') from None


# ============================================================== the bag

def _is_identity(order: np.ndarray) -> bool:
    return len(order) == 0 or (int(order[0]) == 0 and int(order[-1]) == len(order) - 1
                               and bool(np.all(np.diff(order) == 1)))


def _time_order(times: np.ndarray) -> np.ndarray:
    """Stable permutation sorting `times` (arange if already sorted)."""
    if len(times) < 2 or bool(np.all(times[1:] >= times[:-1])):
        return np.arange(len(times))
    return np.argsort(times, kind='stable')


def _resolve_files(path: Path) -> tuple[Path, list[Path], Optional[dict]]:
    if path.is_file():
        if path.name == _metadata.METADATA_FILE:
            path = path.parent
        else:
            return path.parent, [path], None
    if not path.is_dir():
        raise BagError(f'{path}: no such bag (not a directory or .mcap file)')
    meta = None
    try:
        meta = _metadata.read_metadata(path)
    except BagError:
        meta = None           # a damaged metadata.yaml: the .mcap files still tell everything
    files: list[Path] = []
    if meta is not None:
        for rel in meta.get('relative_file_paths') or []:
            candidate = path / Path(str(rel)).name
            if candidate.is_file():
                files.append(candidate)
    if not files:
        def order(p: Path):
            stem = p.stem.rsplit('_', 1)
            return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else 0, p.name)
        files = sorted(path.glob('*.mcap'), key=order)
    if not files:
        raise BagError(f'{path}: no .mcap file in the bag directory')
    return path, files, meta


class Bag:
    """An indexed bag; arrays are decoded on demand (and cached)."""

    def __init__(self, path: Path, files: list[_McapFile], meta: Optional[dict]):
        self.path = path
        self.metadata = meta
        self._files = files
        self.files = [f.path for f in files]
        self.complete = all(f.complete for f in files)
        self.truncated = any(f.truncated or not f.complete for f in files)
        self._cache: dict = {}
        # per topic: list of (file, indices sorted by log time)
        self._streams: dict[str, list[tuple[_McapFile, np.ndarray]]] = {}
        infos: dict[str, dict] = {}
        for f in files:
            if len(f.channel_ids) == 0:
                continue
            # the usual case, a time-ordered file, needs no permutation (and no 8-byte-per-
            # message arange and identity check): the same rows as _time_order gives
            times = f.log_time
            in_order = len(times) < 2 or bool(np.all(times[1:] >= times[:-1]))
            order = None if in_order else np.argsort(times, kind='stable')
            ch_sorted = f.channel_ids if in_order else f.channel_ids[order]
            for cid in np.nonzero(np.bincount(ch_sorted))[0].tolist():
                topic, encoding, sid, meta_ch = f.channels[cid]
                type_name = f.schemas.get(sid, ('', '', b''))[0]
                idx = np.flatnonzero(ch_sorted == cid) if in_order else order[ch_sorted == cid]
                self._streams.setdefault(topic, []).append((f, idx))
                info = infos.setdefault(topic, {
                    'name': topic, 'type': type_name, 'count': 0,
                    'serialization_format': encoding,
                    'offered_qos_profiles': meta_ch.get('offered_qos_profiles', ''),
                    'type_description_hash': meta_ch.get('topic_type_hash', '')})
                if info['type'] != type_name:
                    raise BagError(f'{path}: topic {topic} has two types '
                                   f'({info["type"]}, {type_name})')
                info['count'] += len(idx)
        self.topics: dict[str, TopicInfo] = {k: TopicInfo(**v) for k, v in sorted(infos.items())}
        times = [f.log_time for f in files if len(f.log_time)]
        self.message_count = int(sum(len(t) for t in times))
        self.start_ns = int(min(t.min() for t in times)) if times else 0
        self.end_ns = int(max(t.max() for t in times)) if times else 0

    # -------------------------------------------------- basics

    def __enter__(self) -> 'Bag':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._cache.clear()
        self._streams.clear()
        for f in self._files:
            f.close()

    @property
    def duration(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def time_range(self, topics: Optional[Iterable[str]] = None) -> tuple[int, int]:
        """(first, last) log time [ns] over `topics` (default all); (0, 0) if none."""
        names = [self.topic(t) for t in topics] if topics is not None else list(self.topics)
        times = [self._log_times(t) for t in names]
        times = [t for t in times if len(t)]
        if not times:
            return 0, 0
        return int(min(t.min() for t in times)), int(max(t.max() for t in times))

    def topic(self, name: Optional[str] = None, type_name: Optional[str] = None) -> str:
        """Full topic name for `name` (exact, '/'+name, or a unique suffix match), or the
        unique topic of `type_name` when name is None."""
        if name is None:
            found = [t for t, i in self.topics.items() if i.type == type_name]
            if len(found) != 1:
                raise BagError(f'{self.path}: {len(found)} topics of type {type_name} '
                               f'({", ".join(found) or "none"}); name one')
            return found[0]
        if name in self.topics:
            return name
        if '/' + name.lstrip('/') in self.topics:
            return '/' + name.lstrip('/')
        found = [t for t in self.topics if names_topic(name, t)]
        if len(found) == 1:
            return found[0]
        raise BagError(f'{self.path}: no topic {name!r} (has {", ".join(self.topics) or "none"})')

    def _typed(self, name: Optional[str], type_name: str) -> str:
        topic = self.topic(name, type_name)
        if self.topics[topic].type != type_name:
            raise BagError(f'{self.path}: {topic} is {self.topics[topic].type}, not {type_name}')
        return topic

    def _log_times(self, topic: str) -> np.ndarray:
        parts = [f.log_time[idx] for f, idx in self._streams[topic]]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    def _groups(self, topic: str, decode_column) -> tuple[list, np.ndarray, int]:
        """Groups over all files with rows offset into one concatenated stream, the
        permutation that sorts that stream by log time, and its length."""
        groups = []
        base = 0
        for f, idx in self._streams[topic]:
            for g in _decode_stream(f, idx, decode_column, topic):
                groups.append(g._replace(rows=g.rows + base))
            base += len(idx)
        return groups, _time_order(self._log_times(topic)), base

    # -------------------------------------------------- typed arrays

    def joint_states(self, topic: Optional[str] = None) -> JointStates:
        topic = self._typed(topic, JOINT_STATE)
        key = ('js', topic)
        if key not in self._cache:
            groups, order, n = self._groups(topic, _js.decode_column)
            rank = np.empty(n, np.int64)
            rank[order] = np.arange(n)
            names: list[str] = []
            for g in sorted(groups, key=lambda g: int(rank[g.rows].min())):
                for nm in g.layout.meta['names']:
                    if nm not in names:
                        names.append(nm)
            col = {nm: i for i, nm in enumerate(names)}
            everything = np.arange(len(names))
            stamp_ns = np.zeros(n, np.int64)
            arrays: dict = {'position': None, 'velocity': None, 'effort': None}
            for g in groups:
                v = g.values
                stamp_ns[g.rows] = v['sec'].astype(np.int64) * 1_000_000_000 + v['nsec']
                cols = np.array([col[nm] for nm in g.layout.meta['names']], dtype=np.int64)
                whole = len(g.rows) == n and np.array_equal(cols, everything)
                for k in arrays:
                    a = v[k]
                    if a.shape[1] == 0:
                        continue
                    if a.shape[1] != len(cols):
                        raise BagError(f'{self.path}: {topic}: {k} has {a.shape[1]} values '
                                       f'for {len(cols)} names')
                    if whole:
                        arrays[k] = a
                        continue
                    if arrays[k] is None:
                        arrays[k] = np.full((n, len(names)), np.nan)
                    if np.array_equal(cols, everything):
                        arrays[k][g.rows] = a
                    else:
                        arrays[k][np.ix_(g.rows, cols)] = a
            for k in arrays:
                if arrays[k] is None:
                    arrays[k] = np.full((n, len(names)), np.nan)
            log_ns = self._log_times(topic)
            if not _is_identity(order):
                log_ns, stamp_ns = log_ns[order], stamp_ns[order]
                arrays = {k: a[order] for k, a in arrays.items()}
            self._cache[key] = JointStates(
                stamp=stamp_ns / 1e9, log_time=log_ns / 1e9, names=tuple(names),
                position=arrays['position'], velocity=arrays['velocity'],
                effort=arrays['effort'], stamp_ns=stamp_ns, log_time_ns=log_ns)
        return self._cache[key]

    def float64_multi_array(self, topic: Optional[str] = None) -> Float64MultiArrays:
        topic = self._typed(topic, FLOAT64_MULTI_ARRAY)
        key = ('fma', topic)
        if key not in self._cache:
            groups, order, n = self._groups(topic, _fma.decode_column)
            width = max((g.values['data'].shape[1] for g in groups), default=0)
            data = np.full((n, width), np.nan)
            for g in groups:
                a = g.values['data']
                data[g.rows, :a.shape[1]] = a
            log_ns = self._log_times(topic)[order]
            self._cache[key] = Float64MultiArrays(log_time=log_ns / 1e9, data=data[order],
                                                  log_time_ns=log_ns)
        return self._cache[key]

    def clock(self, topic: Optional[str] = None) -> ClockTimes:
        topic = self._typed(topic, CLOCK)
        key = ('clock', topic)
        if key not in self._cache:
            groups, order, n = self._groups(topic, _clock.decode_column)
            time_ns = np.zeros(n, np.int64)
            for g in groups:
                time_ns[g.rows] = (g.values['sec'].astype(np.int64) * 1_000_000_000
                                   + g.values['nsec'])
            log_ns = self._log_times(topic)[order]
            time_ns = time_ns[order]
            self._cache[key] = ClockTimes(time=time_ns / 1e9, log_time=log_ns / 1e9,
                                          time_ns=time_ns, log_time_ns=log_ns)
        return self._cache[key]

    def read(self, topic: str) -> Any:
        """The typed arrays of `topic`, whatever of the supported types it is."""
        topic = self.topic(topic)
        type_name = self.topics[topic].type
        if type_name == JOINT_STATE:
            return self.joint_states(topic)
        if type_name == FLOAT64_MULTI_ARRAY:
            return self.float64_multi_array(topic)
        if type_name == CLOCK:
            return self.clock(topic)
        raise BagError(f'{self.path}: no array reader for {type_name} ({topic}); use raw()')

    # -------------------------------------------------- raw messages

    def raw(self, topic: str) -> tuple[np.ndarray, list]:
        """(log_time_ns (N,), [serialized bytes]) of one topic, in log-time order."""
        topic = self.topic(topic)
        times, datas = [], []
        for f, idx in self._streams[topic]:
            times.append(f.log_time[idx])
            datas.extend(f.data(int(i)) for i in idx)
        t = np.concatenate(times) if times else np.zeros(0, np.int64)
        order = np.argsort(t, kind='stable')
        return t[order], [datas[i] for i in order]

    def records(self, topics: Optional[Iterable[str]] = None) -> Iterator[Record]:
        """Every message (or those of `topics`) in log-time order."""
        wanted = set(self.topic(t) for t in topics) if topics is not None else set(self.topics)
        parts = []
        for topic in sorted(wanted):
            for k, (f, idx) in enumerate(self._streams[topic]):
                parts.append((topic, f, idx))
        if not parts:
            return
        times = np.concatenate([f.log_time[idx] for _, f, idx in parts])
        which = np.concatenate([np.full(len(idx), k, np.int32)
                                for k, (_, _, idx) in enumerate(parts)])
        where = np.concatenate([idx for _, _, idx in parts])
        order = np.argsort(times, kind='stable')
        types = [self.topics[t].type for t, _, _ in parts]
        for i in order.tolist():
            k = int(which[i])
            topic, f, _ = parts[k]
            yield Record(topic, types[k], int(times[i]), f.data(int(where[i])))


def names_topic(name: str, topic: str) -> bool:
    """Whether `name` may name `topic` as `Bag.topic` resolves names: the same, with a
    leading '/', or a suffix after a '/' (``joint_states`` names ``/robot/joint_states``)."""
    bare = name.lstrip('/')
    return topic in (name, '/' + bare) or topic.endswith('/' + bare)


def read_bag(directory: Union[str, os.PathLike], *, verify_crc: bool = True,
             allow_empty: bool = False) -> Bag:
    """Indexes a bag directory (or a single .mcap file). Raises BagError, one line, if it is
    missing, corrupt, truncated to nothing or (unless allow_empty) holds no message."""
    path = Path(directory)
    root, paths, meta = _resolve_files(path)
    files = []
    try:
        for p in paths:
            files.append(_McapFile(p, verify_crc=verify_crc))
    except BaseException:
        for f in files:
            f.close()
        raise
    bag = Bag(root, files, meta)
    if bag.message_count == 0 and not allow_empty:
        bag.close()
        raise BagError(f'{root}: bag holds no messages')
    return bag


#: Messages per window of `iter_windows`: small enough that a window's arrays stay below
#: glibc's mmap threshold (so their memory is reused, not faulted in anew each time), large
#: enough that numpy's per-call overhead is nothing per message.
WINDOW_MESSAGES = 1 << 17


def iter_windows(directory: Union[str, os.PathLike], *, verify_crc: bool = True,
                 window_messages: int = WINDOW_MESSAGES,
                 topics: Optional[Iterable[str]] = None) -> Iterator[Bag]:
    """The bag as consecutive `Bag` windows of whole chunks (about `window_messages`
    messages each), in file order, for reading a bag of any size in bounded memory.

    Each window is a `Bag` over its messages only (its `topics` are those it holds) and is
    closed when the next one is produced. Errors are the same as `read_bag`'s, raised when
    the walk reaches them; a bag cut short by a crash ends with its last complete chunk.

    `topics`: names (as `Bag.topic` takes them, see `names_topic`); a window then holds only
    the messages of the topics they name (its counts and times are theirs). Where windows are
    cut does not depend on it.
    """
    path = Path(directory)
    root, paths, meta = _resolve_files(path)
    keep = None
    if topics is not None:
        names = list(topics)

        def keep(channels):
            return [cid for cid, ch in channels.items()
                    if any(names_topic(n, ch[0]) for n in names)]
    for p in paths:
        f = _McapFile(p, verify_crc=verify_crc, index=False)
        try:
            for w in _windows(f, verify_crc, window_messages, keep):
                bag = Bag(root, [w], meta)
                try:
                    yield bag
                finally:
                    bag.close()
        finally:
            f.close()


def iter_records(directory: Union[str, os.PathLike],
                 topics: Optional[Iterable[str]] = None) -> Iterator[Record]:
    """(topic, type, log_time_ns, data) of every message, in log-time order."""
    bag = read_bag(directory)
    try:
        yield from bag.records(topics)
    finally:
        bag.close()
