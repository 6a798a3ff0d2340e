"""The reader on bags as ``ros2 bag record -s mcap`` writes them: zstd chunks of 768 KiB written
by the mcap library's own writer (the bench's generator), checked against independent readers
(mcap + mcap-ros2-support, rosbags), against the same messages in uncompressed chunks, and on
damaged and truncated files, and the segments the chunks are decompressed into
(tvsl_control.bag.inflate) to their reuse."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from tvsl_control.bag.errors import BagError
from tvsl_control.bag.reader import iter_windows, read_bag
from benchmarks.bagfile import write_pipeline_bag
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


@pytest.mark.parametrize('window_messages', [5000, 10**7])
def test_report_of_the_zstd_bag_equals_the_uncompressed_one(bags, window_messages):
    """The report's numbers do not depend on the container: peaks bit for bit; the ITAE
    bit for bit in one window, else to 1e-13 relative (windows are whole chunks, and the
    two writers cut chunks at other messages: the same terms summed in another order,
    rounding ~1e-16 x sqrt(12 000))."""
    from benchmarks.bag_zstd import compare_reports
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


@pytest.mark.parametrize('segment_chunks', [1, 2.5])
def test_segments_are_refilled_only_once_nothing_views_them(bags, monkeypatch,
                                                            segment_chunks):
    """Windows read their chunks in the inflater's segments, whose buffers are reused (at
    most SEGMENTS of them; segments of 1 and of 2.5 chunks here, so that the bag's ~9 chunks go round it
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


def _chunk_records(path):
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    return summary.chunk_indexes


# ------------------------------------------------------- windows

def _read_windows(d, window_messages, topics=None):
    """Per window: its topics and counts, times, and the columns a report reads."""
    out = []
    for w in iter_windows(d, window_messages=window_messages, topics=topics):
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


COMMANDS = '/effort_controller/commands'


def test_windows_of_named_topics_hold_only_those(bags):
    """topics= keeps the messages of the topics the names name (the reference by a suffix
    without its namespace), with their counts and times; the cut is that of all topics."""
    zstd, _ = bags
    whole = _read_windows(zstd, 5000)
    named = _read_windows(zstd, 5000, topics=['joint_states', 'reference'])
    assert len(named) == len(whole)
    for x, y in zip(named, whole):
        assert [t for t, _ in x[0]] == [STATES, REFERENCE]
        assert x[0] == [(t, c) for t, c in y[0] if t in (STATES, REFERENCE)]
        assert x[1] == sum(c for _, c in x[0])
        for u, v in zip(x[4:], y[4:14]):
            np.testing.assert_array_equal(u, v)


def test_an_error_of_the_walk_is_raised_after_the_windows_before_it(bags, tmp_path):
    """A CRC-damaged chunk: the BagError naming the chunk comes after the windows before
    it (one message per window here: every state before the chunk is read)."""
    zstd, _ = bags
    chunks = _chunks(_file(zstd))
    offset = chunks[3][0]
    crc_at = offset + 9 + 24

    def bad_crc(raw):
        raw[crc_at:crc_at + 4] = struct.pack('<I', struct.unpack_from('<I', raw, crc_at)[0] ^ 1)
    path = _copy_with(zstd, tmp_path / 'crc', bad_crc)
    n = 0
    with pytest.raises(BagError, match=rf'corrupt chunk at byte {offset} \(CRC mismatch\)'):
        for w in iter_windows(path, window_messages=1):
            n += len(w.joint_states(STATES)) if STATES in w.topics else 0
    from io import BytesIO

    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    topics, before = {}, 0          # the states of the chunks before it, by mcap's reader
    with pytest.raises(EndOfFile):
        for r in StreamReader(BytesIO(_file(zstd).read_bytes()[:offset])).records:
            if isinstance(r, Channel):
                topics[r.id] = r.topic
            before += isinstance(r, Message) and topics[r.channel_id] == STATES
    assert n == before > 0


def test_windows_of_the_smallest_records(tmp_path):
    """Messages with empty payloads (31-byte records, the least: the most messages per byte
    of a segment) in zstd chunks, windows of several chunks, several windows to a segment:
    every message of every window as mcap's own reader reads the file."""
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
    windows = [list(bag.records()) for bag in iter_windows(path, window_messages=40_000)]
    assert len(windows) >= 3 and sum(map(len, windows)) == 150_000
    with open(path, 'rb') as fh:
        theirs = [(ch.topic, m.log_time, bytes(m.data))
                  for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)]
    ours = [(r.topic, r.log_time_ns, r.data) for window in windows for r in window]
    assert ours == theirs
