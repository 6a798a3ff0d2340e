"""BagWriter / read_bag against independent readers (rosbags, mcap + mcap-ros2-support)."""
from __future__ import annotations

import os
import shutil
import struct
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from tvsl_control.bag import definitions
from tvsl_control.bag.errors import BagError
from tvsl_control.bag.reader import iter_windows, read_bag
from tvsl_control.bag.writer import BagWriter

JS, FMA, CLK = 'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray', \
    'rosgraph_msgs/msg/Clock'
T0 = 1_765_000_000_123_456_789
QOS_YAML = '\n'.join([
    '- history: keep_last', '  depth: 10', '  reliability: reliable', '  durability: volatile',
    '  deadline:', '    sec: 9223372036', '    nsec: 854775807',
    '  lifespan:', '    sec: 9223372036', '    nsec: 854775807',
    '  liveliness: automatic',
    '  liveliness_lease_duration:', '    sec: 9223372036', '    nsec: 854775807',
    '  avoid_ros_namespace_conventions: false'])
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def share(pkg: str, name: str) -> str:
    return (Path(sys.prefix) / 'share' / pkg / 'msg' / f'{name}.msg').read_text()


def rosbags_decode(raw: bytes, msgtype: str):
    """rosbags' deserializer. Its size check allows 3 trailing bytes, but Fast CDR (rclpy)
    pads a message that ends in an empty float64[] to 8: accept up to 7, and no more."""
    msgdef = TYPESTORE.get_msgdef(msgtype)
    msg, pos = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, TYPESTORE)
    assert 0 <= len(raw) - 4 - pos <= 7
    return msg


def make_messages(n_js: int = 400, seed: int = 3):
    """(topic, type, log_time_ns, ros message, serialized) in log-time order.

    Serialized once: Fast CDR leaves alignment padding uninitialised, so serializing the same
    message twice need not give the same bytes."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_js):
        t = T0 + i * 5_000_000 + int(rng.integers(0, 1000))
        js = JointState()
        stamp = i * 0.005
        js.header.stamp.sec = int(stamp)
        js.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9))
        js.header.frame_id = 'base_link' if i < 300 else ''
        if i < 250:
            js.name = ['joint1', 'joint2']
        else:                      # a broadcaster that reorders and adds a joint
            js.name = ['joint3', 'joint2', 'joint1']
        k = len(js.name)
        js.position = rng.normal(size=k).tolist()
        js.velocity = rng.normal(size=k).tolist()
        js.effort = [] if i % 7 == 3 else rng.normal(size=k).tolist()
        out.append(('/joint_states', JS, t, js, serialize_message(js)))
        cmd = Float64MultiArray()
        if i % 50 == 0:
            cmd.layout.dim = [MultiArrayDimension(label='joints', size=2, stride=2)]
        cmd.data = rng.normal(size=2).tolist()
        out.append(('/effort_controller/commands', FMA, t + 100_000, cmd, serialize_message(cmd)))
        if i % 4 == 0:
            clk = Clock()
            clk.clock.sec = 100 + i // 200
            clk.clock.nanosec = (i % 200) * 5_000_000
            out.append(('/clock', CLK, t + 200_000, clk, serialize_message(clk)))
    return out


def write_bag(directory: Path, messages, **kwargs) -> Path:
    with BagWriter(directory, **kwargs) as writer:
        writer.add_topic('/joint_states', JS, QOS_YAML)
        writer.add_topic('/effort_controller/commands', FMA, QOS_YAML)
        writer.add_topic('/clock', CLK)
        for topic, _, t, _, data in messages:
            writer.write(topic, data, t, publish_time_ns=t - 1000)
    return directory


def write_lz4(directory: Path, messages, chunk_size: int, **options) -> Path:
    """`messages` as one .mcap of mcap's own Writer: lz4 chunks, chunk index only, no
    metadata.yaml (as `ros2 bag record` can write with a storage preset). `options` go to
    the Writer (say, message indexes, or no chunks)."""
    from mcap.writer import CompressionType, IndexType, Writer
    directory.mkdir()
    options = {'index_types': IndexType.CHUNK, **options}
    with open(directory / f'{directory.name}_0.mcap', 'wb') as handle:
        w = Writer(handle, chunk_size=chunk_size, compression=CompressionType.LZ4, **options)
        w.start(profile='ros2', library='test')
        schemas, channels = {}, {}
        for topic, msgtype, t, _, data in messages:
            if msgtype not in schemas:
                schemas[msgtype] = w.register_schema(msgtype, 'ros2msg',
                                                     definitions.full_text(msgtype).encode())
            if topic not in channels:
                channels[topic] = w.register_channel(topic, 'cdr', schemas[msgtype])
            w.add_message(channels[topic], log_time=t, data=data, publish_time=t)
        w.finish()
    return directory


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    messages = make_messages()
    bag = write_bag(tmp_path_factory.mktemp('bags') / 'sample', messages, chunk_size=4096)
    return bag, messages


def js_equal(a, b) -> bool:
    return (a.header.stamp.sec == b.header.stamp.sec
            and a.header.stamp.nanosec == b.header.stamp.nanosec
            and a.header.frame_id == b.header.frame_id and list(a.name) == list(b.name)
            and list(a.position) == list(b.position) and list(a.velocity) == list(b.velocity)
            and list(a.effort) == list(b.effort))


def fma_equal(a, b) -> bool:
    return (list(a.data) == list(b.data) and a.layout.data_offset == b.layout.data_offset
            and [(d.label, d.size, d.stride) for d in a.layout.dim]
            == [(d.label, d.size, d.stride) for d in b.layout.dim])


def same(msgtype, got, sent) -> bool:
    if msgtype == JS:
        return js_equal(got, sent)
    if msgtype == FMA:
        return fma_equal(got, sent)
    return got.clock.sec == sent.clock.sec and got.clock.nanosec == sent.clock.nanosec


# ------------------------------------------------------------------ definitions

def test_definition_text_is_rosbag2s_ros2msg_layout():
    sep = '\n' + '=' * 80 + '\n'
    expected_js = (share('sensor_msgs', 'JointState') + sep + 'MSG: std_msgs/Header\n'
                   + share('std_msgs', 'Header') + sep + 'MSG: builtin_interfaces/Time\n'
                   + share('builtin_interfaces', 'Time'))
    assert definitions.message_definition(JS) == ('ros2msg', expected_js)
    expected_fma = (share('std_msgs', 'Float64MultiArray')
                    + sep + 'MSG: std_msgs/MultiArrayLayout\n'
                    + share('std_msgs', 'MultiArrayLayout')
                    + sep + 'MSG: std_msgs/MultiArrayDimension\n'
                    + share('std_msgs', 'MultiArrayDimension'))
    assert definitions.full_text(FMA) == expected_fma
    assert definitions.full_text('rosgraph_msgs/Clock') == (
        share('rosgraph_msgs', 'Clock') + sep + 'MSG: builtin_interfaces/Time\n'
        + share('builtin_interfaces', 'Time'))
    assert definitions.type_description_hash(JS).startswith('RIHS01_')
    with pytest.raises(BagError):
        definitions.message_definition('no_such_pkg/msg/Nothing')


# ------------------------------------------------------------------ MCAP structure

def test_mcap_schema_channels_profile_and_summary(sample):
    bag, messages = sample
    path = bag / 'sample_0.mcap'
    with open(path, 'rb') as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        summary = reader.get_summary()
        meta = list(reader.iter_metadata())
    assert header.profile == 'ros2'
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(messages)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {JS, FMA, CLK}
    for name, schema in schemas.items():
        assert schema.encoding == 'ros2msg'
        assert schema.data.decode() == definitions.full_text(name)
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {'/joint_states', '/effort_controller/commands', '/clock'}
    for topic, channel in channels.items():
        assert channel.message_encoding == 'cdr'
        expected = QOS_YAML if topic != '/clock' else '[]'
        assert channel.metadata['offered_qos_profiles'] == expected
        assert channel.metadata['topic_type_hash'] == definitions.type_description_hash(
            summary.schemas[channel.schema_id].name)
    by_channel = {c.id: sum(1 for m in messages if m[0] == c.topic) for c in channels.values()}
    assert dict(summary.statistics.channel_message_counts) == by_channel
    assert len(summary.chunk_indexes) > 5
    (record,) = [m for m in meta if m.name == 'rosbag2']
    serialized = yaml.safe_load(record.metadata['serialized_metadata'])
    assert serialized['message_count'] == len(messages)


def test_every_index_of_the_summary_points_at_its_record(sample):
    """The summary as mcap's StreamReader parses it (chunk CRCs checked): each chunk index
    gives the offset, length, times and sizes of its chunk, and the offset of each channel's
    message index; the summary offsets give each group's records; the statistics count the
    messages; the footer's CRC is the specification's (crc32 of the summary section and the
    footer up to the CRC)."""
    from io import BytesIO
    from mcap import records as R
    from mcap.opcode import Opcode
    bag, messages = sample
    data = (bag / 'sample_0.mcap').read_bytes()

    def record_at(offset):
        reader = StreamReader(BytesIO(data[offset:]), skip_magic=True, emit_chunks=True)
        return next(iter(reader.records))

    assert sum(isinstance(r, R.Message) for r in StreamReader(
        BytesIO(data), validate_crcs=True).records) == len(messages)
    every = list(StreamReader(BytesIO(data), emit_chunks=True).records)
    summary = make_reader(BytesIO(data)).get_summary()
    assert len(summary.chunk_indexes) == sum(isinstance(r, R.Chunk) for r in every) > 5
    for ci in summary.chunk_indexes:
        chunk = record_at(ci.chunk_start_offset)
        assert isinstance(chunk, R.Chunk) and chunk.compression == ''
        assert (chunk.message_start_time, chunk.message_end_time) == \
            (ci.message_start_time, ci.message_end_time)
        assert len(chunk.data) == ci.compressed_size == ci.uncompressed_size
        assert ci.chunk_length == 9 + 8 * 4 + 4 + 4 + len(chunk.data)   # times, sizes, crc
        inside = {}               # offset in the chunk -> (channel, log time) of a message
        at = 0
        while at < len(chunk.data):
            op, n = struct.unpack_from('<BQ', chunk.data, at)
            if op == 0x05:
                inside[at] = struct.unpack_from('<HIQ', chunk.data, at + 9)[::2]
            at += 9 + n
        assert (min(t for _, t in inside.values()), max(t for _, t in inside.values())) == \
            (chunk.message_start_time, chunk.message_end_time)
        total, indexed = 0, {}
        for channel_id, offset in ci.message_index_offsets.items():
            index = record_at(offset)
            assert isinstance(index, R.MessageIndex) and index.channel_id == channel_id
            indexed.update({at: (channel_id, log_time) for log_time, at in index.records})
            total += 9 + 2 + 4 + 16 * len(index.records)
        assert indexed == inside          # every message of the chunk, once, as it is
        assert ci.message_index_length == total
    stats = summary.statistics
    assert stats.message_count == len(messages) and stats.chunk_count == len(
        summary.chunk_indexes)
    assert stats.message_start_time == min(m[2] for m in messages)
    assert stats.message_end_time == max(m[2] for m in messages)
    data_end = next(i for i, r in enumerate(every) if isinstance(r, R.DataEnd))
    flat = list(StreamReader(BytesIO(data)).records)      # chunks opened: their records too
    in_data = flat[:next(i for i, r in enumerate(flat) if isinstance(r, R.DataEnd))]
    assert (stats.schema_count, stats.channel_count, stats.metadata_count) == tuple(
        sum(isinstance(r, k) for r in in_data) for k in (R.Schema, R.Channel, R.Metadata))
    (meta_index,) = summary.metadata_indexes
    meta = record_at(meta_index.offset)
    assert isinstance(meta, R.Metadata) and meta.name == meta_index.name == 'rosbag2'
    assert data[meta_index.offset + meta_index.length] in (0x06, 0x0F)   # next record
    footer = every[-1]
    assert isinstance(footer, R.Footer)
    kinds = {R.Schema: Opcode.SCHEMA, R.Channel: Opcode.CHANNEL,
             R.Statistics: Opcode.STATISTICS, R.ChunkIndex: Opcode.CHUNK_INDEX,
             R.MetadataIndex: Opcode.METADATA_INDEX}
    summary_records = every[data_end + 1:-1]
    groups = [r for r in summary_records if isinstance(r, R.SummaryOffset)]
    # the mcap library also writes an empty group of attachment indexes
    kinds[R.AttachmentIndex] = Opcode.ATTACHMENT_INDEX
    assert sorted(g.group_opcode for g in groups) == sorted(kinds.values())
    for offset in groups:         # the whole group, nothing more: every record of its kind
        blob = data[offset.group_start:offset.group_start + offset.group_length]
        if offset.group_opcode == Opcode.ATTACHMENT_INDEX:
            assert not blob
            continue
        group = []
        with pytest.raises(EndOfFile):   # a slice has no closing magic: it ends so
            for r in StreamReader(BytesIO(blob), skip_magic=True, emit_chunks=True).records:
                group.append(r)
        assert {kinds[type(r)] for r in group} == {offset.group_opcode}
        assert len(group) == sum(kinds.get(type(r)) == offset.group_opcode
                                 for r in summary_records)
    end = len(data) - 8 - 4               # the CRC, then the closing magic
    assert footer.summary_crc == zlib.crc32(data[footer.summary_start:end])


def test_chunk_and_bag_times_are_the_least_and_greatest_written(tmp_path):
    """Log times written out of order (a recorder hears topics in any order): each chunk's,
    the statistics' and metadata.yaml's start and end are the least and greatest."""
    d = tmp_path / 'b'
    with BagWriter(d) as writer:
        writer.add_topic('/x', JS)
        for k in (30, 10, 20, 5, 40, 35):
            writer.write('/x', b'\x00\x01\x00\x00', T0 + k)
            if k == 20:
                writer.flush()
    with open(d / 'b_0.mcap', 'rb') as handle:
        summary = make_reader(handle).get_summary()
    assert [(c.message_start_time - T0, c.message_end_time - T0)
            for c in summary.chunk_indexes] == [(10, 30), (5, 40)]
    stats = summary.statistics
    assert (stats.message_start_time - T0, stats.message_end_time - T0) == (5, 40)
    info = yaml.safe_load((d / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['starting_time']['nanoseconds_since_epoch'] == T0 + 5
    assert info['duration']['nanoseconds'] == 35


def test_mcap_ros2_decoder_reads_every_message(sample):
    bag, messages = sample
    with open(bag / 'sample_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        got = [(c.topic, s.name, m.log_time, m.publish_time, d)
               for s, c, m, d in reader.iter_decoded_messages(log_time_order=True)]
    assert len(got) == len(messages)
    for (topic, msgtype, t, pub, decoded), (s_topic, s_type, s_t, sent, _) in zip(got, messages):
        assert (topic, msgtype, t, pub) == (s_topic, s_type, s_t, s_t - 1000)
        assert same(msgtype, decoded, sent)


def test_rosbags_reads_every_message(sample):
    bag, messages = sample
    with RosbagsReader(bag) as reader:
        assert reader.message_count == len(messages)
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {
            '/joint_states': JS, '/effort_controller/commands': FMA, '/clock': CLK}
        for topic, conn in conns.items():
            assert conn.msgcount == sum(1 for m in messages if m[0] == topic)
            assert conn.msgdef.data == definitions.full_text(conn.msgtype)
            assert conn.ext.serialization_format == 'cdr'
        qos = conns['/joint_states'].ext.offered_qos_profiles
        assert len(qos) == 1 and qos[0].depth == 10
        got = [(c.topic, c.msgtype, t, rosbags_decode(raw, c.msgtype))
               for c, t, raw in reader.messages()]
    assert len(got) == len(messages)
    got.sort(key=lambda g: g[2])
    for (topic, msgtype, t, decoded), (s_topic, _, s_t, sent, _) in zip(got, messages):
        assert (topic, t) == (s_topic, s_t)
        if msgtype == JS:
            assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == \
                (sent.header.stamp.sec, sent.header.stamp.nanosec)
            assert decoded.name == list(sent.name)
            for field in ('position', 'velocity', 'effort'):
                assert decoded.__getattribute__(field).tolist() == list(getattr(sent, field))
        elif msgtype == FMA:
            assert decoded.data.tolist() == list(sent.data)
            assert [d.label for d in decoded.layout.dim] == [d.label for d in sent.layout.dim]
        else:
            assert (decoded.clock.sec, decoded.clock.nanosec) == \
                (sent.clock.sec, sent.clock.nanosec)


def test_metadata_yaml_has_what_rosbag2_needs(sample):
    bag, messages = sample
    text = (bag / 'metadata.yaml').read_text()
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == ['sample_0.mcap']
    times = [m[2] for m in messages]
    assert info['starting_time'] == {'nanoseconds_since_epoch': min(times)}
    assert info['duration'] == {'nanoseconds': max(times) - min(times)}
    assert info['message_count'] == len(messages)
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['files'] == [{'path': 'sample_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': min(times)},
                              'duration': {'nanoseconds': max(times) - min(times)},
                              'message_count': len(messages)}]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    for name, entry in topics.items():
        meta = entry['topic_metadata']
        assert entry['message_count'] == sum(1 for m in messages if m[0] == name)
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == definitions.type_description_hash(meta['type'])
        expected = yaml.safe_load(QOS_YAML) if name != '/clock' else []
        assert meta['offered_qos_profiles'] == expected
    # yaml-cpp's block layout, as rosbag2 writes it
    assert ('\n        offered_qos_profiles:\n          - history: keep_last\n'
            '            depth: 10\n') in text
    assert '\n  custom_data: ~\n' in text and '\n  compression_format: ""\n' in text


# ------------------------------------------------------------------ fast reader

def test_fast_reader_agrees_with_rosbags(sample):
    bag, messages = sample
    with RosbagsReader(bag) as reader:
        decoded = {}
        for conn, t, raw in reader.messages():
            decoded.setdefault(conn.topic, []).append((t, rosbags_decode(raw, conn.msgtype)))
    for v in decoded.values():
        v.sort(key=lambda x: x[0])
    with read_bag(bag) as ours:
        assert ours.complete and not ours.truncated
        assert {t: (i.type, i.count) for t, i in ours.topics.items()} == {
            t: (msgtype, len(decoded[t])) for t, msgtype in
            [('/joint_states', JS), ('/effort_controller/commands', FMA), ('/clock', CLK)]}
        js = ours.joint_states()
        ref = decoded['/joint_states']
        assert js.names == ('joint1', 'joint2', 'joint3')
        assert js.log_time_ns.tolist() == [t for t, _ in ref]
        np.testing.assert_array_equal(js.log_time, np.array([t for t, _ in ref]) / 1e9)
        assert js.stamp_ns.tolist() == [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                        for _, m in ref]
        for field in ('position', 'velocity', 'effort'):
            expected = np.full((len(ref), 3), np.nan)
            for row, (_, m) in enumerate(ref):
                values = getattr(m, field)
                for name, value in zip(m.name, values):
                    expected[row, js.names.index(name)] = value
            np.testing.assert_array_equal(getattr(js, field), expected)
        cmd = ours.float64_multi_array('effort_controller/commands')
        ref = decoded['/effort_controller/commands']
        np.testing.assert_array_equal(cmd.data, np.array([m.data for _, m in ref]))
        assert cmd.log_time_ns.tolist() == [t for t, _ in ref]
        clk = ours.clock()
        ref = decoded['/clock']
        assert clk.time_ns.tolist() == [m.clock.sec * 10**9 + m.clock.nanosec for _, m in ref]
        np.testing.assert_allclose(clk.time, clk.time_ns / 1e9)
        records = list(ours.records())
        assert [r.log_time_ns for r in records] == [m[2] for m in messages]
        assert [r.data for r in records] == [m[4] for m in messages]
        assert [r.topic for r in records] == [m[0] for m in messages]


# ------------------------------------------------------------------ crashes

def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset of chunk, messages in it), from the intact file's summary."""
    with open(path, 'rb') as handle:
        summary = make_reader(handle).get_summary()
    out = []
    with open(path, 'rb') as handle:
        data = handle.read()
    for index in summary.chunk_indexes:
        n = sum(len(data[o + 9 + 2 + 4:o + 9 + 2 + 4 + struct.unpack_from(
            '<I', data, o + 9 + 2)[0]]) // 16 for o in index.message_index_offsets.values())
        out.append((index.chunk_start_offset + index.chunk_length, n))
    return out


@pytest.mark.parametrize('fraction', [0.55, 0.9])
def test_truncated_mcap_reads_up_to_last_complete_chunk(sample, tmp_path, fraction):
    bag, messages = sample
    original = bag / 'sample_0.mcap'
    cut_bag = tmp_path / 'cut'
    cut_bag.mkdir()
    data = original.read_bytes()
    cut = int(len(data) * fraction)
    (cut_bag / 'cut_0.mcap').write_bytes(data[:cut])     # no metadata.yaml either
    expected = sum(n for end, n in chunk_ends(original) if end <= cut)
    assert 0 < expected < len(messages)

    # an independent streaming reader gets the same messages, then hits the cut (mcap 1.6
    # raises EndOfFile, or struct.error when the cut falls inside a message-index record)
    streamed = []
    with open(cut_bag / 'cut_0.mcap', 'rb') as handle:
        with pytest.raises((EndOfFile, struct.error)):
            for record in StreamReader(handle).records:
                if isinstance(record, Message):
                    streamed.append((record.log_time, record.data))
    assert len(streamed) == expected

    with read_bag(cut_bag) as ours:
        assert not ours.complete and ours.truncated
        assert ours.message_count == expected
        records = list(ours.records())
        assert [(r.log_time_ns, r.data) for r in records] == sorted(streamed)
        assert [(r.topic, r.log_time_ns) for r in records] == \
            [(m[0], m[2]) for m in messages[:expected]]
        js = ours.joint_states()
        with read_bag(bag) as full:
            whole = full.joint_states()
            cols = [whole.names.index(n) for n in js.names]
            np.testing.assert_array_equal(js.position, whole.position[:len(js), cols])
            np.testing.assert_array_equal(js.stamp, whole.stamp[:len(js)])


def test_writer_closes_a_chunk_every_flush_period(tmp_path):
    """Simulated SIGKILL: copy the files while the writer is still open."""
    directory = tmp_path / 'live'
    writer = BagWriter(directory, flush_period_s=0.2)
    try:
        assert yaml.safe_load((directory / 'metadata.yaml').read_text())[
            'rosbag2_bagfile_information']['message_count'] == 0
        writer.add_topic('/joint_states', JS)
        sent = []
        for i in range(20):
            m = JointState()
            m.name = ['a']
            m.position = [float(i)]
            sent.append(serialize_message(m))
            writer.write('/joint_states', sent[-1], T0 + i)
        time.sleep(0.6)               # no further writes: the flusher thread closes the chunk
        snapshot = tmp_path / 'snapshot'
        shutil.copytree(directory, snapshot)
    finally:
        writer.finish()
        writer.finish()               # idempotent
    info = yaml.safe_load((snapshot / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == 20
    assert info['relative_file_paths'] == ['live_0.mcap']
    with read_bag(snapshot) as bag:
        assert not bag.complete
        assert [r.data for r in bag.records()] == sent
    with open(snapshot / 'live_0.mcap', 'rb') as handle:
        got = []
        with pytest.raises(EndOfFile):
            for record in StreamReader(handle).records:
                if isinstance(record, Message):
                    got.append(record.data)
    assert got == sent
    with read_bag(directory) as bag:
        assert bag.complete and bag.message_count == 20


# ------------------------------------------------------------------ refusals and errors

def test_overwrite_is_refused_unless_asked(tmp_path):
    directory = tmp_path / 'bag'
    write_bag(directory, make_messages(5))
    with pytest.raises(BagError, match='already exists'):
        BagWriter(directory)
    assert issubclass(BagError, ValueError)
    (directory / 'notes.txt').write_text('keep me')
    write_bag(directory, make_messages(3), overwrite=True)
    assert (directory / 'notes.txt').read_text() == 'keep me'
    with read_bag(directory) as bag:
        assert bag.topics['/joint_states'].count == 3
    with pytest.raises(BagError):
        BagWriter(tmp_path / 'file.txt' / '..')
    (tmp_path / 'plain').write_text('x')
    with pytest.raises(BagError, match='not a directory'):
        BagWriter(tmp_path / 'plain')


def test_writer_rejects_misuse(tmp_path):
    with BagWriter(tmp_path / 'b') as writer:
        with pytest.raises(BagError):
            writer.write('/nope', b'\x00\x01\x00\x00', T0)
        with pytest.raises(BagError):
            writer.add_topic('relative', JS)
        writer.add_topic('/x', JS)
        with pytest.raises(BagError):
            writer.add_topic('/x', FMA)
    with pytest.raises(BagError):
        writer.write('/x', b'', T0)


@pytest.mark.parametrize('times', [(-1, None), (1 << 64, None), (T0, -5), (T0, 1 << 64)],
                         ids=['log<0', 'log>=2**64', 'publish<0', 'publish>=2**64'])
def test_a_refused_time_loses_nothing(tmp_path, times):
    """A time MCAP cannot hold (uint64 ns) is refused with the rule it breaks, whether it is
    the chunk's first message or not, and the bag is finished with every other message and
    a summary that mcap's reader reads."""
    d = tmp_path / 'b'
    sent = [bytes([0, 1, 0, 0, i]) for i in range(3)]
    with BagWriter(d) as writer:
        writer.add_topic('/x', JS)
        for k, data in enumerate(sent):
            if k in (0, 2):
                with pytest.raises(BagError, match=r'\[0, 2\*\*64\)'):
                    writer.write('/x', b'bad', times[0], publish_time_ns=times[1])
            writer.write('/x', data, T0 + k)
    with open(d / 'b_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        assert reader.get_summary().statistics.message_count == 3
        got = [(m.log_time, m.data) for _, _, m in reader.iter_messages()]
    assert got == [(T0 + k, data) for k, data in enumerate(sent)]
    with read_bag(d) as bag:
        assert bag.complete and [r.data for r in bag.records()] == sent


def one_line_error(path) -> str:
    with pytest.raises(BagError) as info:
        read_bag(path)
    message = str(info.value)
    assert message and '\n' not in message
    return message


def test_empty_and_corrupt_bags_raise_bag_error(tmp_path, sample):
    bag, _ = sample
    assert 'no such bag' in one_line_error(tmp_path / 'missing')
    (tmp_path / 'emptydir').mkdir()
    assert 'no .mcap' in one_line_error(tmp_path / 'emptydir')
    with BagWriter(tmp_path / 'nomsg') as writer:
        writer.add_topic('/joint_states', JS)
    assert 'no messages' in one_line_error(tmp_path / 'nomsg')
    assert read_bag(tmp_path / 'nomsg', allow_empty=True).message_count == 0

    data = (bag / 'sample_0.mcap').read_bytes()
    cases = {
        'zero': b'',
        'magic': data[:8],
        'header_cut': data[:20],
        'random': os.urandom(4096),
        'garbage_after_header': data[:8] + b'\x55' * 100,
    }
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF      # inside a chunk: its CRC no longer matches
    cases['flipped'] = bytes(flipped)
    for name, content in cases.items():
        d = tmp_path / name
        d.mkdir()
        (d / f'{name}_0.mcap').write_bytes(content)
        one_line_error(d)
    assert 'CRC' in one_line_error(tmp_path / 'flipped')


def test_single_mcap_and_missing_metadata(sample, tmp_path):
    bag, messages = sample
    with read_bag(bag / 'sample_0.mcap') as direct:
        assert direct.message_count == len(messages)
    copy = tmp_path / 'nometa'
    copy.mkdir()
    shutil.copy(bag / 'sample_0.mcap', copy / 'whatever.mcap')
    with read_bag(copy) as b:
        assert b.message_count == len(messages) and b.metadata is None
        assert len(b.joint_states()) == sum(1 for m in messages if m[0] == '/joint_states')


def test_every_cut_point_reads_complete_chunks_only(sample, tmp_path):
    bag, messages = sample
    original = bag / 'sample_0.mcap'
    data = original.read_bytes()
    ends = chunk_ends(original)
    rng = np.random.default_rng(0)
    cuts = sorted(set(rng.integers(100, len(data), 25).tolist()
                      + [e for e, _ in ends[:3]] + [e + 1 for e, _ in ends[:3]]))
    d = tmp_path / 'cut'
    d.mkdir()
    for cut in cuts:
        (d / 'cut_0.mcap').write_bytes(data[:cut])
        expected = sum(n for end, n in ends if end <= cut)
        with read_bag(d, allow_empty=True) as ours:
            assert ours.message_count == expected, cut
            assert [r.log_time_ns for r in ours.records()] == [m[2] for m in messages[:expected]]


def test_fast_reader_with_many_layouts(tmp_path):
    """More distinct CDR layouts than templates (a counter in frame_id, growing names)."""
    sent = []
    with BagWriter(tmp_path / 'many') as writer:
        writer.add_topic('/joint_states', JS)
        for i in range(300):
            m = JointState()
            m.header.stamp.sec = i
            m.header.frame_id = f'frame{i}'
            m.name = [f'j{k}' for k in range(1 + i % 5)]
            m.position = [i + 0.1 * k for k in range(len(m.name))]
            m.velocity = [] if i % 3 else [-1.0 * k for k in range(len(m.name))]
            m.effort = [0.5] * len(m.name)
            sent.append(m)
            writer.write('/joint_states', serialize_message(m), T0 + i)
    with read_bag(tmp_path / 'many') as bag:
        js = bag.joint_states()
    assert js.names == tuple(f'j{k}' for k in range(5))
    assert js.stamp.tolist() == [float(i) for i in range(300)]
    for i, m in enumerate(sent):
        n = len(m.name)
        np.testing.assert_array_equal(js.position[i, :n], m.position)
        assert np.isnan(js.position[i, n:]).all()
        if m.velocity:
            np.testing.assert_array_equal(js.velocity[i, :n], m.velocity)
        else:
            assert np.isnan(js.velocity[i]).all()


def test_fast_reader_reads_compressed_chunks_of_another_writer(tmp_path):
    """An MCAP written by mcap's own Writer with lz4 chunks (as `ros2 bag record` can with a
    storage preset), no metadata.yaml, no message index."""
    messages = make_messages(120)
    d = write_lz4(tmp_path / 'other', messages, chunk_size=2000)
    with read_bag(d) as bag:
        assert bag.message_count == len(messages)
        assert [r.data for r in bag.records()] == [m[4] for m in messages]
        js = bag.joint_states()
        assert len(js) == sum(1 for m in messages if m[0] == '/joint_states')
        np.testing.assert_array_equal(js.position[:, 0], [m[3].position[0] for m in messages
                                                           if m[0] == '/joint_states'])


def _drop_message_index(path: Path, nth: int) -> int:
    """Rewrites the .mcap at `path` without its `nth` message-index record (its summary
    offsets are left stale: the fast reader does not need them); returns that record's
    number of messages."""
    data = path.read_bytes()
    out, p, seen, dropped = bytearray(data[:8]), 8, 0, 0
    while p + 9 <= len(data):
        op, n = data[p], int.from_bytes(data[p + 1:p + 9], 'little')
        record = data[p:p + 9 + n]
        if op == 7 and seen == nth:
            dropped = int.from_bytes(record[11:15], 'little') // 16
        else:
            out += record
        seen += op == 7
        p += 9 + n
        if op == 2:            # footer: the closing magic follows
            break
    path.write_bytes(bytes(out + data[p:]))
    return dropped


@pytest.mark.parametrize('layout', ['message indexes', 'an index missing', 'no chunks'])
def test_fast_reader_reads_every_layout_of_another_writer(tmp_path, layout, monkeypatch):
    """mcap's Writer with message indexes (the reader takes positions from them: no chunk
    is parsed record by record past its schemas and channels), with one chunk's index of
    one channel taken out (those messages are found by parsing the gaps between the indexed
    ones, then merged in file order), and with no chunks at all (messages, schemas and
    channels as top-level records)."""
    from mcap.writer import IndexType
    from tvsl_control.bag import mcap_file
    parsed = []                   # messages found by the record-by-record parse
    scan = mcap_file.McapFile._scan

    def counting_scan(self, local, base, p, end, found, chunk):
        n = len(found)
        scan(self, local, base, p, end, found, chunk)
        parsed.append(len(found) - n)
    monkeypatch.setattr(mcap_file.McapFile, '_scan', counting_scan)
    messages = make_messages(120)
    options = ({'use_chunking': False} if layout == 'no chunks'
               else {'index_types': IndexType.ALL})
    d = write_lz4(tmp_path / 'other', messages, chunk_size=2000, **options)
    dropped = 0
    if layout == 'an index missing':
        dropped = _drop_message_index(next(d.glob('*.mcap')), 3)
        assert dropped > 0
    f = mcap_file.McapFile(next(d.glob('*.mcap')))
    try:                          # file order, each message once
        assert len(f.data_pos) == len(messages) and np.all(np.diff(f.data_pos) > 0)
    finally:
        f.close()
    if layout != 'no chunks':
        assert sum(parsed) == dropped
    with read_bag(d) as bag:
        assert bag.message_count == len(messages)
        got = list(bag.records())
        assert [(r.topic, r.log_time_ns, r.data) for r in got] == \
            [(m[0], m[2], m[4]) for m in messages]
        js = bag.joint_states()
        np.testing.assert_array_equal(js.log_time_ns, [m[2] for m in messages
                                                       if m[0] == '/joint_states'])
        np.testing.assert_array_equal(js.position[:, 0], [m[3].position[0] for m in messages
                                                           if m[0] == '/joint_states'])


def _windowed(directory, topic, window_messages):
    """(stamp_ns, position, effort, windows) of `topic` read through iter_windows."""
    parts, windows = [], 0
    for w in iter_windows(directory, window_messages=window_messages):
        windows += 1
        if topic in w.topics:
            js = w.joint_states(topic)
            parts.append((js.stamp_ns.copy(), js.position.copy(), js.effort.copy()))
    return (*(np.concatenate([p[i] for p in parts]) for i in range(3)), windows)


@pytest.mark.parametrize('window_messages', [1, 37, 10**6])
def test_windows_cover_the_bag_once_in_order(sample, window_messages):
    """iter_windows (the streaming report's reader) gives the messages read_bag gives, each
    once, whatever the window size; the sample has two joint
    layouts and empty efforts."""
    bag, messages = sample
    with read_bag(bag) as whole:
        js = whole.joint_states('/joint_states')
        stamp, position, effort = js.stamp_ns, js.position, js.effort
    counts = {}
    for w in iter_windows(bag, window_messages=window_messages):
        for t, info in w.topics.items():
            counts[t] = counts.get(t, 0) + info.count
    want = {}     # from what was written, so a topic the windows miss is missed here too
    for m in messages:
        want[m[0]] = want.get(m[0], 0) + 1
    assert len(want) >= 3 and counts == want
    # windows are whole chunks, so a window's joint columns follow its own first message:
    # compare by name
    parts = []
    for w in iter_windows(bag, window_messages=window_messages):
        part = w.joint_states('/joint_states')
        cols = [part.names.index(nm) if nm in part.names else None for nm in js.names]
        pos = np.column_stack([part.position[:, c] if c is not None
                               else np.full(len(part), np.nan) for c in cols])
        parts.append((part.stamp_ns, pos))
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), stamp)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), position)


def test_windows_of_compressed_chunks_and_a_truncated_file(tmp_path):
    """lz4 chunks of mcap's own writer (each window gets its own decompressed arena), and a
    file cut mid-chunk: the windows end with the last complete chunk, like read_bag."""
    messages = [m for m in make_messages(240) if m[0] == '/joint_states']  # one layout
    d = write_lz4(tmp_path / 'lz4', messages, chunk_size=3000)
    with read_bag(d) as whole:
        want = whole.joint_states('/joint_states')
    stamp, position, _, windows = _windowed(d, '/joint_states', 40)
    assert windows > 3
    np.testing.assert_array_equal(stamp, want.stamp_ns)
    np.testing.assert_array_equal(position, want.position)
    cut = tmp_path / 'cut'
    cut.mkdir()
    raw = (d / 'lz4_0.mcap').read_bytes()
    (cut / 'cut_0.mcap').write_bytes(raw[:len(raw) * 2 // 3])
    with read_bag(cut) as whole:
        want = whole.joint_states('/joint_states').stamp_ns
    assert 0 < len(want) < 240
    np.testing.assert_array_equal(_windowed(cut, '/joint_states', 40)[0], want)

