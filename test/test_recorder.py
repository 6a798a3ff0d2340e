"""mcap_recorder as a process over DDS; its bags checked with rosbags and mcap's stream reader."""
from __future__ import annotations

import os
import signal
import struct
import time

import pytest
import rclpy
import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.bag.reader import read_bag
from test_nodes import wait_until

RATE = 200.0
DURATION = 2.0
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
WRITE_WAIT = 0.01  # s: the recorder's writer thread writes what was taken every 5 ms
FLUSH = 0.5        # s: the recorder's flush_period in the SIGKILL test (its parameter)
CLOSES = 4         # chunk closes the SIGKILL test waits for while the states come
# metadata.yaml's mtime comes from the kernel's coarse clock: at most one tick behind the write
MTIME_RES_NS = int(time.clock_getres(getattr(time, 'CLOCK_REALTIME_COARSE', 5)) * 1e9)


@pytest.fixture
def node(ros):
    context = rclpy.Context()
    rclpy.init(context=context)
    n = rclpy.create_node('recorder_test', context=context)
    yield n
    n.destroy_node()
    rclpy.shutdown(context=context)


def joint_state(i: int) -> JointState:
    m = JointState()
    m.header.stamp.sec = i // 1000
    m.header.stamp.nanosec = (i % 1000) * 1_000_000
    m.header.frame_id = 'base'
    m.name = ['joint1', 'joint2']
    m.position = [float(i), -0.5 * i]
    m.velocity = [1.0 + i, 2.0]
    m.effort = [0.25 * i, 3.0]
    return m


def wait_for_subscriber(pub, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while pub.get_subscription_count() < 1:
        assert time.monotonic() < deadline, 'recorder never subscribed'
        time.sleep(0.02)


def publish_at_rate(pubs_and_makers, count: int, rate: float = RATE, first: int = 0) -> list:
    """Publishes `count` messages per publisher on a steady schedule (indexes `first`...).
    Returns, per publisher, the system time [ns] just before and just after each publish()
    call, as this process kept it."""
    times = [[] for _ in pubs_and_makers]
    start = time.monotonic()
    for i in range(count):
        delay = start + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for (pub, make), kept in zip(pubs_and_makers, times):
            msg = make(first + i)
            before = time.time_ns()
            pub.publish(msg)
            kept.append((before, time.time_ns()))
    return times


def all_acked(pub, timeout: float = 20.0) -> None:
    """Every message of reliable `pub` is in the recorder's reader (no fixed sleep): the
    recorder takes what is queued before it closes the bag on SIGINT/SIGTERM."""
    assert pub.wait_for_all_acked(Duration(seconds=timeout)), 'the recorder did not ack'


def start_recorder(ros, tmp_path, *extra):
    bag = tmp_path / 'rec'
    proc = ros.start('tvsl_control.nodes.mcap_recorder', '--ros-args', '-p', f'output:={bag}',
                     *extra)
    return proc, bag


def check_rosbags_reads_exactly(bag, topic: str, count: int) -> None:
    with RosbagsReader(bag) as reader:
        (conn,) = [c for c in reader.connections if c.topic == topic]
        assert conn.msgtype == 'sensor_msgs/msg/JointState'
        got = [TYPESTORE.deserialize_cdr(raw, conn.msgtype)
               for _, _, raw in reader.messages(connections=[conn])]
    assert len(got) == count
    for i, m in enumerate(got):
        sent = joint_state(i)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == \
            (sent.header.stamp.sec, sent.header.stamp.nanosec)
        assert m.header.frame_id == 'base' and m.name == ['joint1', 'joint2']
        assert m.position.tolist() == list(sent.position)
        assert m.velocity.tolist() == list(sent.velocity)
        assert m.effort.tolist() == list(sent.effort)


def test_sigint_finishes_a_complete_bag(ros, node, tmp_path):
    proc, bag = start_recorder(ros, tmp_path)
    reliable = node.create_publisher(JointState, 'joint_states', 1000)
    best_effort = node.create_publisher(
        Float64MultiArray, 'effort_controller/commands',
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    wait_for_subscriber(reliable)
    wait_for_subscriber(best_effort)
    count = int(RATE * DURATION)
    # best effort first: each reliable sample follows the best-effort one of its index from the
    # same participant to the same one, so once every reliable sample is acked the best-effort
    # samples sent before them have arrived too (or were lost): no fixed sleep
    sent_be, sent = publish_at_rate(
        [(best_effort, lambda i: Float64MultiArray(data=[float(i), 1.0])),
         (reliable, joint_state)], count)
    all_acked(reliable)
    acked = time.time_ns()        # every reliable sample was received before this
    out = ros.stop(proc, signal.SIGINT)
    assert proc.returncode == 0, out
    assert f'/joint_states {count} [sensor_msgs/msg/JointState]' in out, out

    with open(bag / 'rec_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        times = {'/joint_states': [], '/effort_controller/commands': []}
        for _, channel, m in reader.iter_messages(log_time_order=False):
            times[channel.topic].append((m.log_time, m.publish_time))
    assert summary is not None and summary.statistics is not None     # finished properly
    check_rosbags_reads_exactly(bag, '/joint_states', count)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert topics['/joint_states']['message_count'] == count
    qos = topics['/effort_controller/commands']['topic_metadata']['offered_qos_profiles']
    assert [q['reliability'] for q in qos] == ['best_effort']
    assert topics['/joint_states']['topic_metadata']['offered_qos_profiles'][0][
        'reliability'] == 'reliable'
    # best effort over loopback: nearly everything arrives, in order
    with read_bag(bag) as ours:
        cmd = ours.float64_multi_array('effort_controller/commands')
        assert len(cmd) >= 0.9 * count
        assert (cmd.data[1:, 0] > cmd.data[:-1, 0]).all()
        js = ours.joint_states()
        assert js.position[:, 0].tolist() == [float(i) for i in range(count)]
    # log time is receive time: each message's lies between its publish() call, as this
    # process timed it, and the moment every sample was acked (not a bag time base of its
    # own); publish time is the source timestamp, taken inside that call. Bounds measured in
    # this run: a stall of either process only moves the receptions inside them.
    assert len(times['/joint_states']) == count
    for (log, publish), (before, after) in zip(times['/joint_states'], sent):
        assert before <= publish <= after <= acked and publish <= log <= acked, \
            (before, publish, after, log, acked)
    assert [log for log, _ in times['/joint_states']] == \
        sorted(log for log, _ in times['/joint_states'])       # reliable: received in order
    for (log, publish), i in zip(times['/effort_controller/commands'], cmd.data[:, 0]):
        before, after = sent_be[int(i)]
        assert before <= publish <= after and publish <= log <= acked, \
            (int(i), before, publish, after, log, acked)


def test_sigterm_finishes_a_complete_bag_in_a_namespace(ros, node, tmp_path):
    proc, bag = start_recorder(ros, tmp_path, '-r', '__ns:=/arm', '-p',
                               'topics:=[joint_states, /clock]')
    pub = node.create_publisher(JointState, '/arm/joint_states', 1000)
    wait_for_subscriber(pub)
    count = int(RATE * DURATION)
    publish_at_rate([(pub, joint_state)], count)
    all_acked(pub)
    out = ros.stop(proc, signal.SIGTERM)
    assert proc.returncode == 0, out
    assert f'wrote {count} messages' in out, out
    assert 'never published: /clock' in out
    with open(bag / 'rec_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count == count
    check_rosbags_reads_exactly(bag, '/arm/joint_states', count)


def metadata_count(bag, seen: dict) -> int:
    """message_count of metadata.yaml, kept in `seen` under its mtime [ns] (the file is
    replaced atomically: the open file is one version; parsed only when it is a new one)."""
    with open(bag / 'metadata.yaml', 'rb') as handle:
        mtime = os.fstat(handle.fileno()).st_mtime_ns
        if mtime not in seen:
            seen[mtime] = yaml.safe_load(handle.read())['rosbag2_bagfile_information'][
                'message_count']
    return seen[mtime]


def test_sigkill_keeps_every_chunk_the_recorder_closed(ros, node, tmp_path):
    """flush_period 0.5 s: while states arrive and after they stop, the recorder closes a chunk
    every flush period (never sooner; it says so in metadata.yaml each time); SIGKILLed just
    after a batch it holds in its open chunk, its bag keeps every message of every chunk it
    closed, opens in a non-seeking reader, and metadata.yaml counts what is on disk. The
    bounds come from the run itself (the recorder's metadata writes, the acks), not from a
    quiet machine's timing: a stalled recorder only closes its chunks later."""
    proc, bag = start_recorder(ros, tmp_path, '-p', f'flush_period:={FLUSH}')
    pub = node.create_publisher(JointState, 'joint_states', 1000)
    wait_for_subscriber(pub)
    closes = {}        # metadata.yaml mtime [ns] -> message count on disk, as the recorder said

    def watch() -> int:
        return metadata_count(bag, closes)

    # states at RATE until the recorder has closed CLOSES chunks while they come, and 0.1 s
    # more: CLOSES - 1 gaps between closes of a steady stream
    count, until = 0, None
    while until is None or count < until:
        pub.publish(joint_state(count))
        count += 1
        if until is None and watch() and sum(1 for n in closes.values() if n) >= CLOSES:
            until = count + int(0.1 * RATE)
        assert count < 20 * FLUSH * RATE, 'no chunk closed within 20 flush periods'
        time.sleep(1.0 / RATE)
    all_acked(pub)                           # every message is in the recorder's reader
    # the flusher closes the last chunk although nothing arrives any more (a flusher that
    # never runs times out here)
    wait_until(lambda: watch() == count, 20.0, 'the chunk closed after the last message')
    batch = 20                               # 0.1 s: in a chunk opened after that close
    publish_at_rate([(pub, joint_state)], batch, first=count)
    all_acked(pub)
    proc.kill()
    proc.communicate(timeout=10)

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['rec_0.mcap']
    # a non-seeking reader opens it and reads up to where the writer was killed
    got = []
    with open(bag / 'rec_0.mcap', 'rb') as handle:
        try:
            for record in StreamReader(handle).records:
                if isinstance(record, Message):
                    got.append(record)
        except (EndOfFile, struct.error):
            pass
    lost = count + batch - len(got)
    said = sorted((t, n) for t, n in closes.items() if n)   # the metadata writes of closes
    gaps = [(b - a) * 1e-9 for (a, n), (b, m) in zip(said, said[1:]) if m > n]
    print(f'SIGKILL lost {lost} of {count + batch} messages; closes said {said}, '
          f'{[round(g, 3) for g in gaps]} s apart')
    assert count <= len(got) <= count + batch, f'lost {lost} of {count} + {batch}'
    assert info['message_count'] == len(got)      # metadata.yaml matches what is on disk
    # one chunk per flush period, not sooner (a write lands at most one coarse-clock tick
    # late in mtime): the close seen while states came, and the one after them
    assert len(said) >= 2 and [n for _, n in said] == sorted(n for _, n in said), said
    assert all(g >= FLUSH - MTIME_RES_NS * 1e-9 for g in gaps), gaps
    # ... and at least every flush period: a stall of the recorder lengthens the gap it falls
    # in, not all of them, so the shortest gap of a steady stream is within 1.5 periods (a
    # flusher at twice the period gives none under 2)
    assert len(gaps) >= CLOSES - 1 and min(gaps) <= 1.5 * FLUSH, gaps
    decoded = [TYPESTORE.deserialize_cdr(m.data, 'sensor_msgs/msg/JointState') for m in got]
    assert [m.position[0] for m in decoded] == [float(i) for i in range(len(got))]
    with read_bag(bag) as ours:
        assert not ours.complete
        assert len(ours.joint_states()) == len(got)


def test_log_time_is_the_dds_reception_time_not_the_take(ros, node, tmp_path):
    """The recorder node in this process, not spun while 20 messages arrive (10 ms apart):
    DDS receives them meanwhile, and the bag's log times are those receptions (rmw's
    received_timestamp, what rosbag2 writes), not the take after the last was acked (a
    condition, not a fixed sleep a stalled host could outlast); publish times are the
    publishers' source timestamps. Read back with mcap. (Its callback times, as before, made a
    lockstep bag's states bursts that bag_play replayed faster than a controller answers.)"""
    from rclpy.parameter import Parameter
    from tvsl_control.nodes.executor import make_executor
    from tvsl_control.nodes.mcap_recorder import McapRecorder
    pub = node.create_publisher(JointState, '/joint_states', 1000)
    context = rclpy.Context()
    rclpy.init(context=context)
    bag = tmp_path / 'rec'
    rec = McapRecorder(context=context, parameter_overrides=[
        Parameter('output', value=str(bag)), Parameter('topics', value=['/joint_states'])])
    executor = make_executor(rec)
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)   # discovery: the recorder subscribes
        assert pub.get_subscription_count() == 1, 'recorder never subscribed'
        sent = []
        for i in range(20):
            before = time.time_ns()
            pub.publish(joint_state(i))
            sent.append((before, time.time_ns()))
            time.sleep(0.01)
        # every sample acked: DDS received them all, and nothing was taken yet (no spin)
        all_acked(pub)
        taken_after = time.time_ns()
        while rec.message_count < 20 and time.monotonic() < deadline + 20.0:
            executor.spin_once(timeout_sec=0.05)
            time.sleep(WRITE_WAIT)
    finally:
        rec.finish()
        executor.shutdown()
        rec.destroy_node()
        rclpy.shutdown(context=context)
    with open(bag / 'rec_0.mcap', 'rb') as handle:
        got = [(m.log_time, m.publish_time) for _, _, m in make_reader(handle).iter_messages()]
    assert len(got) == 20
    delay = [(log - after) * 1e-3 for (log, _), (_, after) in zip(got, sent)]
    print(f'log time after the publish returned: {min(delay):.0f} to {max(delay):.0f} us; '
          f'the take began {(taken_after - sent[-1][1]) * 1e-9:.2f} s after the last')
    for (log, publish), (before, after) in zip(got, sent):
        assert before <= publish <= after        # the source timestamp, taken in publish()
        assert publish <= log < taken_after      # received before anything was taken
