"""mcap_recorder as a process over DDS; its bags checked with rosbags and mcap's stream reader."""
from __future__ import annotations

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

RATE = 200.0
DURATION = 2.0
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
WRITE_WAIT = 0.01  # s: the recorder's writer thread writes what was taken every 5 ms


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


def publish_at_rate(pubs_and_makers, count: int, rate: float = RATE) -> None:
    """Publishes `count` messages per publisher on a steady schedule."""
    start = time.monotonic()
    for i in range(count):
        delay = start + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if i == 0:
            first = time.monotonic()
        for pub, make in pubs_and_makers:
            pub.publish(make(i))
    return time.monotonic() - first      # the publishing span [s], as this process kept it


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
    pub_span = publish_at_rate(
        [(reliable, joint_state),
         (best_effort, lambda i: Float64MultiArray(data=[float(i), 1.0]))], count)
    all_acked(reliable)
    time.sleep(0.05)   # best effort has no ack: a moment for its last messages (>= 90 % asked)
    out = ros.stop(proc, signal.SIGINT)
    assert proc.returncode == 0, out
    assert f'/joint_states {count} [sensor_msgs/msg/JointState]' in out, out

    with open(bag / 'rec_0.mcap', 'rb') as handle:
        summary = make_reader(handle).get_summary()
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
        # log time is receive time: it follows the publishing (not a bag time base of its
        # own); the first and the last message can each be delayed on a loaded machine, so
        # the spans agree to a delivery delay, bounded generously
        span = js.log_time[-1] - js.log_time[0]
        assert abs(span - pub_span) < 0.2 * pub_span + 0.3, (span, pub_span)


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


def test_sigkill_loses_at_most_about_one_second(ros, node, tmp_path):
    proc, bag = start_recorder(ros, tmp_path)
    pub = node.create_publisher(JointState, 'joint_states', 1000)
    wait_for_subscriber(pub)
    count = int(RATE * (DURATION + 0.5))      # the kill falls inside a chunk, not at its end
    publish_at_rate([(pub, joint_state)], count)
    time.sleep(0.05)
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
    lost = count - len(got)
    print(f'SIGKILL lost {lost} of {count} messages ({lost / RATE:.2f} s)')
    assert 0 <= lost <= 1.5 * RATE, f'lost {lost} of {count}'
    assert info['message_count'] == len(got)      # metadata.yaml matches what is on disk
    decoded = [TYPESTORE.deserialize_cdr(m.data, 'sensor_msgs/msg/JointState') for m in got]
    assert [m.position[0] for m in decoded] == [float(i) for i in range(len(got))]
    with read_bag(bag) as ours:
        assert not ours.complete
        assert len(ours.joint_states()) == len(got)


def test_log_time_is_the_dds_reception_time_not_the_take(ros, node, tmp_path):
    """The recorder node in this process, not spun while 20 messages arrive (10 ms apart):
    DDS receives them meanwhile, and the bag's log times are those receptions (rmw's
    received_timestamp, what rosbag2 writes), not the take 0.5 s later; publish times are the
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
        time.sleep(0.5)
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
