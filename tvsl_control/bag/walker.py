"""The record walk of an MCAP file in a child process, beside the decode in this one.

In one process the streaming reader's main thread walks each window (the message headers
gathered from the decompressed chunks) and then decodes it: the GIL runs the two one after
the other, and on two cores that thread is the critical path (the decompression already runs
in the inflater's thread). `windows` gives the same windows as `mcap_file.windows` with the
walk forked off into a child process:

* before the fork, SEGMENTS anonymous shared maps are made; the child's inflater
  decompresses the chunks straight into them (they are its segments);
* the child walks the chunks and writes each window's message headers into a second shared
  map beside the segment's (`_heads_at`), then sends a few numbers through a pipe (so that it
  walks on at once, not when this process reads);
* this process decodes the window in place, in the shared maps, and acknowledges it; the
  child then lets go of the window's chunks, and their segment is refilled.

A window in a segment of the child's own (a chunk larger than a shared map) is sent
through the pipe instead, and so are the headers of file-addressed windows (uncompressed
chunks: this process reads the file's bytes through its own map). A window something here still views when it is acknowledged
retires its map: the child fills a buffer of its own in its place, and sends those windows.
Errors of the walk reach this process as the exception the walk raised, after the windows
before it, as in-process. If this process goes away the child exits (its pipe ends); if the
child dies, the reader raises BagError.
"""
from __future__ import annotations

import collections
import mmap
import multiprocessing
import os
import pickle
import signal
import sys
import threading
from typing import Callable, Iterator, Optional

import numpy as np

from . import inflate as _inflate
from .errors import BagError
from .mcap_file import Headers, McapFile, Window, window_parts

#: Whether `available` may say yes (off: the walk always runs in the reader's process; the
#: benchmark's "before").
CHILD_PROCESS = True

_FIELDS = tuple(zip(Headers._fields, (np.int64, np.int64, np.uint16, np.int64)))
#: In a headers map, the int64 fields first (8-byte aligned), then the channel ids.
_ORDER = ('pos', 'length', 'log_time', 'channel')
_HEAD_BYTES = 26                # one message's fields


def _heads_at(offset: int) -> int:
    """Where in a headers map the headers of a window whose records start at byte `offset` of
    its segment go: a window of n messages spans >= 31 n bytes of records (the least message
    record), so at 40/31 of the record offset (rounded down to 8) every window of a segment
    has room for its 26 n bytes before the next window's place."""
    return 8 * (offset * 40 // (31 * 8))


def _heads_place(chunks: list) -> int:
    """Where the headers of the window of `chunks` (consecutive, in one segment) go."""
    return _heads_at(min(c.offset for c in chunks))


def _heads_map_size(segment_bytes: int) -> int:
    return _heads_at(segment_bytes) + 8 + _HEAD_BYTES


#: This process's ends of the pipes of every walk running now: a child closes them all, so
#: that it sees the reader go (EOF, EPIPE) and a second walk's child does not hold the
#: first's pipes open.
_LIVE: set = set()


def available() -> bool:
    """Whether `windows` can run here: Linux (fork, and `mmap.resize` to tell a viewed map),
    two CPUs usable, not a daemonic process (it may not have children: a Pool worker), no
    other Python thread (a fork copies only the calling thread; a lock another thread holds
    would stay held in the child) and no rclpy loaded (its DDS threads are native ones)."""
    if not CHILD_PROCESS or sys.platform != 'linux' or 'rclpy' in sys.modules:
        return False
    if multiprocessing.current_process().daemon:
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return cpus >= 2 and threading.active_count() == 1


class _Arena:
    """A window's bytes here: a shared map, or the bytes the child sent."""

    def __init__(self, buf, used: int):
        self.buf, self.used = buf, used

    def array(self) -> np.ndarray:
        return np.frombuffer(self.buf, dtype=np.uint8, count=self.used)


def _viewed(m: mmap.mmap) -> bool:
    try:
        m.resize(len(m))            # refused while a buffer of it is exported
    except Exception:               # BufferError; anything else: cannot tell, so viewed
        return True
    return False


def windows(f: McapFile, verify_crc: bool, window_messages: int,
            keep: Optional[Callable[[dict], list]] = None) -> Iterator[Window]:
    """`mcap_file.windows(f, ...)`, the walk in a child process (see the module)."""
    ctx = multiprocessing.get_context('fork')
    size = _inflate.SEGMENT_BYTES
    shared = tuple(mmap.mmap(-1, size) for _ in range(_inflate.SEGMENTS))
    heads_maps = tuple(mmap.mmap(-1, _heads_map_size(size)) for _ in shared)
    rx, tx = ctx.Pipe(duplex=False)             # windows: the child -> here
    ack_rx, ack_tx = ctx.Pipe(duplex=False)     # acknowledgements: here -> the child
    child = ctx.Process(target=_serve, name='mcap-walk', daemon=True,
                        args=(f, verify_crc, window_messages, keep, shared, heads_maps, tx,
                              ack_rx))
    _LIVE.update((rx, ack_tx))
    try:
        child.start()
        tx.close()
        ack_rx.close()
        while True:
            try:
                msg = rx.recv()
                if msg[0] == 'window':
                    _, slot, schemas, channels, profile, used, shipped, n, at = msg
                    if slot is None:
                        heads = Headers(*(np.frombuffer(rx.recv_bytes(), dt)
                                          for _, dt in _FIELDS))
                    else:
                        heads = _heads_in(heads_maps[slot], n, at)
                    data = rx.recv_bytes() if shipped else None
            except EOFError:
                child.join(timeout=5)
                raise BagError(f'{f.path}: the bag walk process ended unexpectedly (exit '
                               f'code {child.exitcode})') from None
            if msg[0] == 'end':
                f.complete, f.truncated, f.profile = msg[1:]
                return
            if msg[0] == 'error':
                raise msg[1]
            f.schemas.update(schemas)
            f.channels.update(channels)
            f.profile = profile
            arena = (None if slot is None and data is None else
                     _Arena(shared[slot] if slot is not None else data, used))
            window = Window(f, heads, arena)
            try:
                yield window
            finally:
                window.close()
                del window, arena, heads
                retire = slot is not None and (_viewed(shared[slot]) or
                                               _viewed(heads_maps[slot]))
                try:
                    ack_tx.send_bytes(b'r' if retire else b'k')
                except OSError:             # the child has finished (or died)
                    pass
    finally:
        _LIVE.difference_update((rx, ack_tx))
        for c in (rx, tx, ack_rx, ack_tx):
            c.close()                       # the child sees EOF / EPIPE and exits
        if child.pid is not None:
            child.join(timeout=5)
            if child.is_alive():
                child.terminate()
                child.join()
        for m in shared + heads_maps:
            try:
                m.close()
            except BufferError:             # something here still views it: it stays
                pass


def _heads_in(m: mmap.mmap, n: int, at: int) -> Headers:
    """The `Headers` of n messages at byte `at` of headers map `m`, as views of it: read
    there, or assigned to (``_heads_in(...).pos[:] = ...``) by the walk."""
    cols = {}
    for name in _ORDER:
        dt = np.dtype(dict(_FIELDS)[name])
        cols[name] = np.frombuffer(m, dtype=dt, count=n, offset=at)
        at += n * dt.itemsize
    return Headers(**cols)


def _current_cpu() -> Optional[int]:
    """The CPU this process runs on (Linux: /proc/self/stat), None if unknown."""
    try:
        with open('/proc/self/stat', 'rb') as fh:
            fields = fh.read().rsplit(b')', 1)[1].split()
        return int(fields[36])          # field 39, "processor"
    except (OSError, IndexError, ValueError):
        return None


def _keep_to_one_cpu() -> None:
    """Keeps the child's two threads (the walk and its inflater) on the CPU it started on:
    the walk then reads the chunks the inflater has just decompressed from that core's cache
    (-10 % wall on the 1-hour zstd bag here), and the reader has the other core(s)."""
    cpu = _current_cpu()
    if cpu is None or not hasattr(os, 'sched_setaffinity'):
        return
    try:
        if cpu in os.sched_getaffinity(0):
            os.sched_setaffinity(0, {cpu})
    except OSError:
        pass


def _serve(f: McapFile, verify_crc: bool, window_messages: int, keep, shared, heads_maps,
           tx, ack_rx) -> None:
    """The child: walks `f`, sends its windows through `tx`, lets go of each window's chunks
    when `ack_rx` says the reader is done with it. Exits when the reader goes away."""
    for c in list(_LIVE):           # the reader's ends (and other walks'): see module
        c.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # Ctrl-C is the reader's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)   # not an application's handler
    _keep_to_one_cpu()
    f.shared = shared
    sent = collections.deque()      # (segment, chunks) of each window sent, oldest first
    lock = threading.Lock()

    def acknowledged():
        while True:
            try:
                retire = ack_rx.recv_bytes() == b'r'
            except (EOFError, OSError):
                os._exit(0)         # the reader is gone: nothing to walk for
            with lock:
                segment, chunks = sent.popleft()
            if retire:
                segment.retire()
            for c in chunks:
                _inflate.Inflater.done(c)
    threading.Thread(target=acknowledged, name='mcap-walk-acks', daemon=True).start()

    def send(*parts) -> None:
        try:
            for x in parts:
                if isinstance(x, tuple):
                    tx.send(x)
                else:
                    tx.send_bytes(x)
        except (BrokenPipeError, ConnectionError):
            os._exit(0)             # the reader stopped reading
    try:
        for heads, segment, chunks in window_parts(f, verify_crc, window_messages, keep):
            slot = segment.slot if segment is not None else None
            shipped = segment is not None and slot is None
            at, data = 0, []
            if slot is not None:
                at = _heads_place(chunks)
                for view, a in zip(_heads_in(heads_maps[slot], len(heads.pos), at), heads):
                    view[:] = a
            elif shipped:           # only the window's own chunks, addressed from their start
                lo = min(c.offset for c in chunks)
                hi = max(c.offset + c.usize for c in chunks)
                heads = heads._replace(pos=heads.pos - lo)
                data = [memoryview(segment.buf)[lo:hi]]
            with lock:
                sent.append((segment, chunks))
            used = len(data[0]) if data else segment.fill if segment is not None else 0
            send(('window', slot, f.schemas, f.channels, f.profile, used, shipped,
                  len(heads.pos), at),
                 *([np.ascontiguousarray(a) for a in heads] if slot is None else []), *data)
            for d in data:
                d.release()
        send(('end', f.complete, f.truncated, f.profile))
    except Exception as exc:        # the walk's own error, raised in the reader
        send(('error', _portable(exc, f)))


def _portable(exc: Exception, f: McapFile) -> Exception:
    """`exc` if it survives a pickle round trip (some exceptions pickle but do not unpickle),
    else a BagError that names it."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return BagError(f'{f.path}: {type(exc).__name__}: {exc}')


__all__ = ['available', 'windows']
