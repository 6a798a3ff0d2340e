"""The reader on bags as ``ros2 bag record -s mcap`` writes them: zstd chunks of 768 KiB written
by the mcap library's own writer (the bench's generator), checked against independent readers
(mcap + mcap-ros2-support, rosbags), against the same messages in uncompressed chunks, and on
damaged and truncated files. The chunks are decompressed in a background thread
(tvsl_control.bag.inflate): these tests also hold that thread to its promises (same bytes,
errors where the walk meets them, no thread left behind)."""
from __future__ import annotations

import multiprocessing
import os
import signal
import struct
import threading

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from tvsl_control.bag.errors import BagError
from tvsl_control.bag.reader import iter_windows, read_bag
from tvsl_control.bench.bagfile import write_pipeline_bag
from tvsl_control.report import summarize_bag

STATES, REFERENCE = '/joint_states', '/smc_controller/reference'
SECONDS = 12.0          # 48 k messages: about 9 chunks of 768 KiB, several reader windows


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('zstd')
    n = write_pipeline_bag(root / 'zstd', duration=SECONDS, container='zstd', check=20)
    m = write_pipeline_bag(root / 'plain', duration=SECONDS, container='bagwriter', check=0)
    assert n == m == 4 * int(SECONDS * 1000)
    return root / 'zstd', root / 'plain'


def _file(d):
    return next(d.glob('*.mcap'))


def _chunks(path):
    """(file offset, compression, compressed size) of every chunk, from mcap's summary."""
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    return [(c.chunk_start_offset, c.compression, c.compressed_size)
            for c in summary.chunk_indexes]


def _inflate_threads():
    return [t for t in threading.enumerate() if t.name == 'mcap-inflate']


def test_the_generated_bag_is_what_rosbag2_writes(bags):
    """zstd chunks of the C++ writer's default size (rosbag2's), every chunk compressed, and
    a metadata.yaml that rosbags opens with the right counts."""
    zstd, _ = bags
    chunks = _chunks(_file(zstd))
    assert len(chunks) >= 5 and {c for _, c, _ in chunks} == {'zstd'}
    with open(_file(zstd), 'rb') as fh:
        summary = make_reader(fh).get_summary()
    sizes = [c.uncompressed_size for c in summary.chunk_indexes[:-1]]
    # the writer closes a chunk once it passes 768 KiB: by less than one message
    assert all(768 * 1024 < s < 768 * 1024 + 400 for s in sizes)
    with RosbagsReader(zstd) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {t: int(SECONDS * 1000) for t in
                      (STATES, REFERENCE, '/smc_controller/sliding',
                       '/effort_controller/commands')}


def test_zstd_bag_reads_as_mcap_ros2_support_decodes_it(bags):
    """Every /joint_states message: stamp, position, velocity, effort against mcap's own
    reader and mcap-ros2-support's decoder (exact: the same float64 bytes)."""
    zstd, _ = bags
    stamp, pos, vel, eff, log = [], [], [], [], []
    with open(_file(zstd), 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, message, msg in reader.iter_decoded_messages(topics=[STATES]):
            stamp.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            pos.append(msg.position)
            vel.append(msg.velocity)
            eff.append(msg.effort)
            log.append(message.log_time)
    with read_bag(zstd) as bag:
        js = bag.joint_states(STATES)
        np.testing.assert_array_equal(js.stamp_ns, stamp)
        np.testing.assert_array_equal(js.log_time_ns, log)
        np.testing.assert_array_equal(js.position, np.array(pos))
        np.testing.assert_array_equal(js.velocity, np.array(vel))
        np.testing.assert_array_equal(js.effort, np.array(eff))
    assert not _inflate_threads()


@pytest.mark.parametrize('window_messages', [1, 5000, 10**7])
def test_windows_of_the_zstd_bag_equal_the_uncompressed_bag(bags, window_messages):
    """The same messages in zstd chunks and in uncompressed ones give the same columns,
    window by window (1 message: a window per chunk; 10**7: the whole bag in one)."""
    zstd, plain = bags

    def columns(d):
        out = {STATES: [], REFERENCE: [], '/effort_controller/commands': []}
        windows = 0
        for w in iter_windows(d, window_messages=window_messages):
            windows += 1
            out[STATES].append(w.joint_states(STATES).position)
            out[REFERENCE].append(w.joint_states(REFERENCE).velocity)
            out['/effort_controller/commands'].append(
                w.float64_multi_array('/effort_controller/commands').data)
        return {k: np.concatenate(v) for k, v in out.items()}, windows
    a, wa = columns(zstd)
    b, _ = columns(plain)
    assert len(a[STATES]) == int(SECONDS * 1000)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    if window_messages == 1:
        assert wa == len(_chunks(_file(zstd)))
    assert not _inflate_threads()


@pytest.mark.parametrize('window_messages', [5000, 10**7])
def test_report_of_the_zstd_bag_equals_the_uncompressed_one(bags, window_messages):
    """The report's numbers do not depend on the container: peaks bit for bit; the ITAE
    bit for bit in one window, else to 1e-13 relative (windows are whole chunks, and the
    two writers cut chunks at other messages: the same terms summed in another order,
    rounding ~1e-16 x sqrt(12 000))."""
    from tvsl_control.bench.bag_zstd import compare_reports
    from tvsl_control.report import report
    zstd, plain = bags
    a = summarize_bag(zstd, window_messages=window_messages)
    b = summarize_bag(plain, window_messages=window_messages)
    assert len(a) == len(b) == 1
    for f in ('max_abs_velocity', 'max_abs_acceleration', 'final_abs_error',
              'max_abs_torque'):
        np.testing.assert_array_equal(getattr(a[0].metrics, f), getattr(b[0].metrics, f))
    if window_messages > 4 * SECONDS * 1000:
        np.testing.assert_array_equal(a[0].metrics.itae, b[0].metrics.itae)
    else:
        np.testing.assert_allclose(a[0].metrics.itae, b[0].metrics.itae, rtol=1e-13, atol=0)
    rel, other = compare_reports(report(a[0]), report(b[0]))
    assert other == 0 and rel <= 1e-13


def _copy_with(src, dst_dir, edit):
    dst_dir.mkdir()
    raw = bytearray(_file(src).read_bytes())
    edit(raw)
    path = dst_dir / f'{dst_dir.name}_0.mcap'
    path.write_bytes(bytes(raw))
    return path


def test_a_damaged_zstd_chunk_is_named(bags, tmp_path):
    """A wrong CRC and a payload that does not decompress are errors naming the chunk's
    byte; without CRC checks the CRC-damaged file reads (its payload is intact)."""
    zstd, _ = bags
    offset, _, csize = _chunks(_file(zstd))[3]
    # chunk record: opcode, length, start, end, uncompressed size, then the CRC
    crc_at = offset + 9 + 24

    def bad_crc(raw):
        raw[crc_at:crc_at + 4] = struct.pack('<I', struct.unpack_from('<I', raw, crc_at)[0] ^ 1)
    path = _copy_with(zstd, tmp_path / 'crc', bad_crc)
    with pytest.raises(BagError, match=rf'corrupt chunk at byte {offset} \(CRC mismatch\)'):
        read_bag(path)
    with pytest.raises(BagError, match=rf'corrupt chunk at byte {offset} \(CRC mismatch\)'):
        for _ in iter_windows(path, window_messages=1):
            pass
    with read_bag(path, verify_crc=False) as bag:
        assert len(bag.joint_states(STATES)) == int(SECONDS * 1000)

    def bad_payload(raw):
        # the chunk's zstd frame starts after its header (compression 'zstd' and the length
        # of the records): zero 64 bytes in its middle
        start = offset + 9 + 32 + 4 + 8 + csize // 2
        raw[start:start + 64] = bytes(64)
    path = _copy_with(zstd, tmp_path / 'payload', bad_payload)
    with pytest.raises(BagError, match=rf'corrupt (chunk|record) at byte {offset}\b'):
        read_bag(path)
    assert not _inflate_threads()


def test_a_truncated_zstd_bag_reads_to_its_last_whole_chunk(bags, tmp_path):
    """Cut inside the 5th chunk: read_bag and the windows give the messages of the first 4
    chunks, the same ones."""
    zstd, _ = bags
    chunks = _chunks(_file(zstd))
    cut_at = chunks[4][0] + chunks[4][2] // 2
    path = _copy_with(zstd, tmp_path / 'cut', lambda raw: raw.__delitem__(slice(cut_at, None)))
    with read_bag(path) as bag:
        assert bag.truncated
        want = bag.joint_states(STATES).stamp_ns
    assert 0 < len(want) < int(SECONDS * 1000)
    got = np.concatenate([w.joint_states(STATES).stamp_ns
                          for w in iter_windows(path, window_messages=3000)])
    np.testing.assert_array_equal(got, want)
    with read_bag(bags[0]) as whole:
        np.testing.assert_array_equal(want, whole.joint_states(STATES).stamp_ns[:len(want)])


def test_leaving_the_windows_early_stops_the_read_ahead(bags):
    """A consumer that stops after one window (a generator closed early) leaves no
    background thread and no open file behind."""
    zstd, _ = bags
    it = iter_windows(zstd, window_messages=2000)
    first = next(it)
    assert len(first.joint_states(STATES)) > 0
    assert _inflate_threads()               # reading ahead while the window is in use
    it.close()
    assert not _inflate_threads()


@pytest.mark.parametrize('segment_chunks', [1, 2.5])
def test_segments_are_refilled_only_once_nothing_views_them(bags, monkeypatch,
                                                            segment_chunks):
    """Windows read their chunks in the inflater's segments, which circulate through a pool
    of SEGMENTS (segments of 1 and of 2.5 chunks here, so that the bag's ~9 chunks go round it
    several times): the columns are those of the uncompressed bag, no more buffers are made
    than the pool holds, and a view a consumer kept of a window keeps its bytes (its segment is
    not refilled; a fresh buffer takes its place)."""
    from tvsl_control.bag import inflate
    zstd, plain = bags
    sizes = sorted(c.uncompressed_size for c in _chunk_records(_file(zstd)))
    monkeypatch.setattr(inflate, 'SEGMENT_BYTES', int(sizes[-1] * segment_chunks))

    def run(keep_first):
        arenas, cols, kept = [], [], None
        for w in iter_windows(zstd, window_messages=10**7):
            f = w._files[0]
            if not any(a is f.arena for a in arenas):
                arenas.append(f.arena)
            if keep_first and kept is None:
                kept = (f.u8, f.u8.copy())
            cols.append(w.joint_states(STATES).position)
        return arenas, np.concatenate(cols), kept
    with read_bag(plain) as bag:
        want = bag.joint_states(STATES).position
    arenas, got, _ = run(False)
    windows_per_pass = len(_chunk_records(_file(zstd))) / max(1, int(segment_chunks))
    assert windows_per_pass > inflate.SEGMENTS
    assert len(arenas) <= inflate.SEGMENTS
    np.testing.assert_array_equal(got, want)
    arenas, got, (view, copy) = run(True)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(view, copy)
    assert len(arenas) == inflate.SEGMENTS + 1     # the kept one is never refilled
    assert not _inflate_threads()


def _chunk_records(path):
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    return summary.chunk_indexes


# ------------------------------------------------------- the walk in a child process

def _walk_children():
    return [p for p in multiprocessing.active_children() if p.name == 'mcap-walk']


def _read_windows(d, process, window_messages, topics=None, pause=0.0):
    """Per window: its topics and counts, times, and the columns a report reads. `pause`
    [s] after each window lets a walk process run ahead of the reader."""
    import time
    out = []
    for w in iter_windows(d, window_messages=window_messages, topics=topics,
                          process=process):
        time.sleep(pause)
        row = [sorted((t, i.count) for t, i in w.topics.items()), w.message_count,
               w.start_ns, w.end_ns]
        for t in (STATES, REFERENCE):
            if t in w.topics:
                js = w.joint_states(t)
                row += [js.stamp_ns, js.log_time_ns, js.position, js.velocity, js.effort]
        if COMMANDS in w.topics:
            row.append(w.float64_multi_array(COMMANDS).data)
        out.append(row)
    return out


def _assert_same_windows(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert len(x) == len(y) and x[:4] == y[:4]
        for u, v in zip(x[4:], y[4:]):
            np.testing.assert_array_equal(u, v)


COMMANDS = '/effort_controller/commands'


@pytest.mark.parametrize('window_messages', [1, 5000, 12000, 10**7])
@pytest.mark.parametrize('container', ['zstd', 'plain'])
def test_the_walk_in_a_child_process_gives_the_same_windows(bags, container,
                                                            window_messages):
    """process=True (the walk forked off, zstd chunks decompressed into shared memory, the
    decode here) gives the windows of the walk in this process: the same cut, topics,
    counts, times and columns, bit for bit; and no child is left behind. (12000 messages:
    windows of two or three chunks, several in one shared segment.)"""
    d = bags[0] if container == 'zstd' else bags[1]
    a = _read_windows(d, False, window_messages)
    b = _read_windows(d, True, window_messages, pause=0.02 if window_messages == 12000 else 0)
    _assert_same_windows(a, b)
    assert sum(len(x[4]) for x in a if len(x) > 4) > 0
    assert not _walk_children() and not _inflate_threads()


@pytest.mark.parametrize('process', [False, True])
def test_windows_of_named_topics_hold_only_those(bags, process):
    """topics= keeps the messages of the topics the names name (the reference by a suffix
    without its namespace), with their counts and times; the cut is that of all topics."""
    zstd, _ = bags
    whole = _read_windows(zstd, False, 5000)
    named = _read_windows(zstd, process, 5000, topics=['joint_states', 'reference'])
    assert len(named) == len(whole)
    for x, y in zip(named, whole):
        assert [t for t, _ in x[0]] == [STATES, REFERENCE]
        assert x[0] == [(t, c) for t, c in y[0] if t in (STATES, REFERENCE)]
        assert x[1] == sum(c for _, c in x[0])
        for u, v in zip(x[4:], y[4:14]):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize('container', ['zstd', 'plain'])
def test_the_report_is_the_same_with_the_walk_in_a_child_process(bags, container):
    """summarize_bag's numbers do not depend on where the walk runs: bit for bit."""
    d = bags[0] if container == 'zstd' else bags[1]
    a = summarize_bag(d, window_messages=5000, process=False)
    b = summarize_bag(d, window_messages=5000, process=True)
    assert len(a) == len(b) == 1
    for f in a[0].metrics.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a[0].metrics, f), getattr(b[0].metrics, f))
    assert a[0].samples == b[0].samples > 0


def test_an_error_of_the_walk_is_raised_after_the_windows_before_it(bags, tmp_path):
    """A CRC-damaged chunk: the child's BagError, naming the chunk, reaches the reader after
    the same windows as in-process; no child is left behind."""
    zstd, _ = bags
    offset = _chunks(_file(zstd))[3][0]
    crc_at = offset + 9 + 24

    def bad_crc(raw):
        raw[crc_at:crc_at + 4] = struct.pack('<I', struct.unpack_from('<I', raw, crc_at)[0] ^ 1)
    path = _copy_with(zstd, tmp_path / 'crc', bad_crc)
    seen = {}
    for process in (False, True):
        n = 0
        with pytest.raises(BagError, match=rf'corrupt chunk at byte {offset} \(CRC mismatch\)'):
            for w in iter_windows(path, window_messages=1, process=process):
                n += len(w.joint_states(STATES)) if STATES in w.topics else 0
        seen[process] = n
    assert seen[True] == seen[False] > 0
    assert not _walk_children()


def test_a_truncated_bag_reads_the_same_with_the_walk_in_a_child_process(bags, tmp_path):
    zstd, _ = bags
    chunks = _chunks(_file(zstd))
    cut_at = chunks[4][0] + chunks[4][2] // 2
    path = _copy_with(zstd, tmp_path / 'cut', lambda raw: raw.__delitem__(slice(cut_at, None)))
    _assert_same_windows(_read_windows(path, False, 3000), _read_windows(path, True, 3000))


def test_leaving_early_or_losing_the_walk_process(bags, monkeypatch):
    """A consumer that stops after one window: the child, waiting for a segment (segments of
    one chunk here), sees the reader's pipes end and exits by itself (code 0, not killed); a
    child that dies mid-bag is a BagError, not a hang or a short read."""
    from tvsl_control.bag import inflate
    zstd, _ = bags
    sizes = sorted(c.uncompressed_size for c in _chunk_records(_file(zstd)))
    monkeypatch.setattr(inflate, 'SEGMENT_BYTES', sizes[-1])
    it = iter_windows(zstd, window_messages=2000, process=True)
    assert len(next(it).joint_states(STATES)) > 0
    child, = _walk_children()
    it.close()
    assert child.exitcode == 0
    assert not _walk_children()
    it = iter_windows(zstd, window_messages=2000, process=True)
    next(it)
    os.kill(_walk_children()[0].pid, signal.SIGKILL)
    with pytest.raises(BagError, match='walk process ended unexpectedly'):
        for _ in it:
            pass
    assert not _walk_children()


_ORPHAN = """
import os, signal, sys
from tvsl_control.bag import inflate
from tvsl_control.bag.reader import iter_windows
inflate.SEGMENT_BYTES = int(sys.argv[2])
it = iter_windows(sys.argv[1], window_messages=2000, process=True)
next(it)
print(' '.join(open(f'/proc/{os.getpid()}/task/{os.getpid()}/children').read().split()),
      flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_reader_leaves_no_walk_process(bags):
    """The reader's process killed mid-bag (SIGKILL: no cleanup runs): its walk process
    sees the pipes end and exits, instead of waiting for a segment forever."""
    import subprocess
    import sys
    import time
    zstd, _ = bags
    size = max(c.uncompressed_size for c in _chunk_records(_file(zstd)))
    out = subprocess.run([sys.executable, '-c', _ORPHAN, str(zstd), str(size)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == -signal.SIGKILL, out.stderr
    pids = [int(p) for p in out.stdout.split()]
    assert len(pids) == 1
    deadline = time.monotonic() + 20
    while os.path.exists(f'/proc/{pids[0]}') and time.monotonic() < deadline:
        with open(f'/proc/{pids[0]}/stat') as fh:
            if fh.read().rsplit(')', 1)[1].split()[0] == 'Z':
                break                       # exited; a zombie until its new parent reaps it
        time.sleep(0.05)
    alive = os.path.exists(f'/proc/{pids[0]}')
    if alive:
        with open(f'/proc/{pids[0]}/stat') as fh:
            alive = fh.read().rsplit(')', 1)[1].split()[0] != 'Z'
    assert not alive


def _says_available(q):
    import sys

    from tvsl_control.bag import walker
    sys.modules.pop('rclpy', None)      # this test's own process may have loaded it
    q.put(walker.available())


def test_the_walk_stays_in_a_daemonic_process():
    """A daemonic process (a Pool worker) may not have children: `available` says no there,
    so join_bag's default does not fail in one; the same process not daemonic says yes (two
    CPUs, Linux, one thread: the daemon flag is what decides)."""
    ctx = multiprocessing.get_context('fork')
    said = {}
    for daemon in (True, False):
        q = ctx.Queue()
        p = ctx.Process(target=_says_available, args=(q,), daemon=daemon)
        p.start()
        said[daemon] = q.get(timeout=30)
        p.join(timeout=30)
    assert said[True] is False
    assert said[False] is (len(os.sched_getaffinity(0)) >= 2)


@pytest.mark.parametrize('segment_chunks', [0.01, 2.5])
def test_shared_segments_are_refilled_only_once_nothing_here_views_them(bags, monkeypatch,
                                                                       segment_chunks):
    """Shared maps of 2.5 chunks (the bag goes round them several times) or smaller than a
    chunk (every window then sent through the pipe): the columns are the uncompressed bag's,
    and a view kept of a window keeps its bytes (its map retires; the child fills a buffer
    of its own instead)."""
    from tvsl_control.bag import inflate
    zstd, plain = bags
    sizes = sorted(c.uncompressed_size for c in _chunk_records(_file(zstd)))
    monkeypatch.setattr(inflate, 'SEGMENT_BYTES', int(sizes[-1] * segment_chunks))
    from tvsl_control.bag import walker
    verdicts = []
    viewed = walker._viewed
    monkeypatch.setattr(walker, '_viewed', lambda m: verdicts.append(viewed(m)) or verdicts[-1])
    with read_bag(plain) as bag:
        want = bag.joint_states(STATES).position
    for keep_first in (False, True):
        kept, cols = None, []
        verdicts.clear()
        for w in iter_windows(zstd, window_messages=10**7, process=True):
            f = w._files[0]
            if keep_first and kept is None:
                kept = (f.u8, f.u8.copy())
            cols.append(w.joint_states(STATES).position)
        np.testing.assert_array_equal(np.concatenate(cols), want)
        if keep_first:
            np.testing.assert_array_equal(*kept)
        if segment_chunks > 1:      # shared maps in use: retired only when viewed
            assert len(verdicts) > 0 and any(verdicts) == keep_first
    assert not _walk_children()


def test_each_window_of_a_segment_has_room_for_its_headers():
    """The headers map places a window whose records start at byte a at _heads_at(a): with
    the least message record (31 bytes), n messages from a leave room for their 26 n bytes of
    headers before the place of the next window (at a + 31 n or later), at every offset; and
    windows of 1 to 5 consecutive chunks of a segment, as full of the least records as they
    can be, get places whose headers do not overlap and fit in the map."""
    from types import SimpleNamespace

    from tvsl_control.bag.walker import _HEAD_BYTES, _heads_at, _heads_map_size, _heads_place
    rng = np.random.default_rng(1)
    for a in [0, 1, 7, 30, 31, 248, *rng.integers(0, 16 << 20, 2000).tolist()]:
        for n in (1, 2, 3, 8, 100, 4097):
            assert _heads_at(a) % 8 == 0
            assert _heads_at(a) + _HEAD_BYTES * n <= _heads_at(a + 31 * n)
    size = 16 << 20
    assert _heads_at(size - 31) + _HEAD_BYTES <= _heads_map_size(size)
    for _ in range(200):
        sizes = rng.integers(31, 1 << 20, 40)
        offsets = np.concatenate(([0], np.cumsum(sizes)[:-1]))
        chunks = [SimpleNamespace(offset=int(o), usize=int(u)) for o, u in zip(offsets, sizes)
                  if o + u <= size]
        k, end = 0, 0
        while k < len(chunks):
            group = chunks[k:k + int(rng.integers(1, 6))]
            k += len(group)
            n = (group[-1].offset + group[-1].usize - group[0].offset) // 31
            at = _heads_place(group)
            assert at >= end and at + _HEAD_BYTES * n <= _heads_map_size(size)
            end = at + _HEAD_BYTES * n


def test_windows_of_the_smallest_records_in_a_child_process(tmp_path):
    """Messages with empty payloads (31-byte records, the least: the most headers per byte
    of a segment) in zstd chunks, windows of several chunks, several windows to a segment,
    the reader pausing so that the walk runs ahead: every message of every window as
    in-process and as mcap's own reader reads the file (the headers of one window must not
    land where the next one's go)."""
    import time

    from mcap.writer import CompressionType, Writer
    path = tmp_path / 'tiny.mcap'
    with open(path, 'wb') as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=768 * 1024)
        w.start('ros2', 'test')
        sid = w.register_schema('std_msgs/msg/Empty', 'ros2msg', b'')
        chans = [w.register_channel(f'/tiny{k}', 'cdr', sid) for k in range(3)]
        for i in range(150_000):
            w.add_message(chans[i % 3], log_time=i * 1000, data=b'', publish_time=i * 1000)
        w.finish()

    def read(process):
        out = []
        for bag in iter_windows(path, window_messages=40_000, process=process):
            out.append(list(bag.records()))
            if process:
                time.sleep(0.05)
        return out
    a, b = read(False), read(True)
    assert len(a) >= 3 and sum(map(len, a)) == 150_000
    assert a == b
    with open(path, 'rb') as fh:
        theirs = [(ch.topic, m.log_time, bytes(m.data))
                  for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)]
    ours = [(r.topic, r.log_time_ns, r.data) for window in b for r in window]
    assert ours == theirs
