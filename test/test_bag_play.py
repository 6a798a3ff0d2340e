"""bag_play as a process: completeness, order, timing, --rate, --topics, --clock, --loop."""
from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.bag.writer import BagWriter

T0 = 1_765_000_000_000_000_000
PLAY = 'tvsl_control.nodes.bag_play'


def schedule() -> list[int]:
    """Irregular log times [ns]: 60 at 10 ms, a 300 ms pause, 40 at 5 ms (span 1.085 s)."""
    t = [i * 10_000_000 for i in range(60)]
    t += [t[-1] + 300_000_000 + i * 5_000_000 for i in range(40)]
    return [T0 + x for x in t]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    directory = tmp_path_factory.mktemp('play') / 'src'
    times = schedule()
    js_data, cmd_data, clock_data = [], [], []
    with BagWriter(directory) as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        writer.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i, t in enumerate(times):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 10_000_000, 10**9)
            m.name = ['joint1', 'joint2']
            m.position = [float(i), 2.0 * i]
            js_data.append(serialize_message(m))
            writer.write('/joint_states', js_data[-1], t)
            if i % 2 == 0:
                cmd_data.append(serialize_message(Float64MultiArray(data=[float(i)])))
                writer.write('/effort_controller/commands', cmd_data[-1], t + 1000)
            if i % 10 == 0:
                c = Clock()
                c.clock.sec = 5               # a recorded sim clock, far from the log times
                c.clock.nanosec = i
                clock_data.append(serialize_message(c))
                writer.write('/clock', clock_data[-1], t + 2000)
    return directory, times, js_data, cmd_data, clock_data


class Listener:
    """Subscriptions in this process, spun in a thread; records (arrival, source stamp, bytes).

    The source stamp is the DDS source timestamp of the sample: the time bag_play wrote it, in
    bag_play's process. Timing is asserted on it, not on the arrival here, which also holds this
    process's own scheduling delays (its executor is starved under load)."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('play_listener', context=self.context)
        self.got: dict[str, list] = {}
        self.lock = threading.Lock()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)

    def subscribe(self, topic, cls, qos=None):
        self.got[topic] = []

        def on_message(data, info, topic=topic):
            with self.lock:
                self.got[topic].append((time.monotonic(), info['source_timestamp'], data))
        self.node.create_subscription(cls, topic, on_message, qos or QoSProfile(depth=1000),
                                      raw=True)

    def start(self):
        self.thread.start()
        return self

    def data(self, topic):
        with self.lock:
            return [d for _, _, d in self.got[topic]]

    def sent(self, topic):
        """When bag_play published each message [s] (DDS source timestamps)."""
        with self.lock:
            return np.array([ns for _, ns, _ in self.got[topic]]) * 1e-9

    def close(self):
        self.executor.shutdown()
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def listener(ros):
    lis = Listener()
    yield lis
    lis.close()


def run_to_end(ros, *args, timeout=30.0) -> str:
    proc = ros.start(PLAY, *args)
    try:
        proc.wait(timeout=timeout)
    except Exception:
        pass
    out = ros.stop(proc)
    assert proc.returncode == 0, out
    return out


def wait_until(predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.02)


def assert_schedule(sent, times, rate):
    """bag_play published message k at (t_k - t_0) / rate after message 0, as it says.

    On the publish times (DDS source stamps), two bounds that a loaded machine cannot break:
    - never ahead of the schedule: a late wake-up only delays a message, and the schedule is
      absolute, so message k goes out at least (t_k - t_0) / rate after message 0. 50 ms of
      slack: message 0 itself may be delayed by a stall after the schedule's start;
    - the median spacing is the recorded one / rate: lateness moves single messages (a late
      one lengthens its gap and shortens the next; a stall sends a few at once), not the
      median. Bounds +-25 %: rate 1 and rate 2 are 2x apart, as fast as possible would be ~0.
    The whole span is not asserted: one stall of the player at the end would stretch it.
    """
    due = (np.array(times) - times[0]) * 1e-9 / rate
    elapsed = sent - sent[0]
    ahead = due - elapsed
    assert ahead.max() < 0.05, f'message {int(np.argmax(ahead))} went out {ahead.max():.3f} s early'
    ratio = np.diff(elapsed) / np.diff(due)
    print(f'rate {rate:g}: median spacing {np.median(ratio):.3f} x the scheduled one, '
          f'span {elapsed[-1]:.3f} s (scheduled {due[-1]:.3f} s)')
    assert 0.75 < np.median(ratio) < 1.25


def test_plays_everything_in_order_with_original_spacing(ros, listener, bag):
    directory, times, js_data, cmd_data, clock_data = bag
    listener.subscribe('/joint_states', JointState)
    listener.subscribe('/effort_controller/commands', Float64MultiArray)
    listener.subscribe('/clock', Clock)
    listener.start()
    out = run_to_end(ros, str(directory), '--wait-for-subscribers', '10')
    assert 'played' in out, out
    wait_until(lambda: len(listener.data('/joint_states')) >= len(js_data))
    assert listener.data('/joint_states') == js_data            # every message, in order
    assert listener.data('/effort_controller/commands') == cmd_data
    assert listener.data('/clock') == clock_data                 # recorded, replayed as is
    assert_schedule(listener.sent('/joint_states'), times, rate=1.0)  # the 300 ms pause too


def test_rate_two_halves_the_duration_and_topics_filters(ros, listener, bag):
    directory, times, js_data, _, _ = bag
    listener.subscribe('/joint_states', JointState)
    listener.subscribe('/effort_controller/commands', Float64MultiArray)
    listener.start()
    out = run_to_end(ros, str(directory), '--rate', '2', '--topics', 'joint_states',
                     '--wait-for-subscribers', '10')
    assert f'{len(js_data)} messages on 1 topics' in out, out
    wait_until(lambda: len(listener.data('/joint_states')) >= len(js_data))
    assert listener.data('/joint_states') == js_data
    assert_schedule(listener.sent('/joint_states'), times, rate=2.0)
    time.sleep(0.2)  # nothing to wait for: commands must not come at all
    assert listener.data('/effort_controller/commands') == []


def test_clock_publishes_bag_time(ros, listener, bag):
    directory, times, js_data, _, _ = bag
    listener.subscribe('/joint_states', JointState)
    listener.subscribe('/clock', Clock, QoSProfile(depth=100,
                                                   reliability=ReliabilityPolicy.BEST_EFFORT))
    listener.start()
    out = run_to_end(ros, str(directory), '--topics', '/joint_states', '/clock', '--clock', '50',
                     '--wait-for-subscribers', '10')
    assert 'recorded /clock is not replayed' in out
    wait_until(lambda: len(listener.data('/joint_states')) >= len(js_data))
    assert listener.data('/joint_states') == js_data
    from rclpy.serialization import deserialize_message
    clocks = [deserialize_message(d, Clock).clock for d in listener.data('/clock')]
    values = np.array([c.sec * 10**9 + c.nanosec for c in clocks])
    span = times[-1] - times[0]
    assert len(values) >= 0.5 * 50 * span * 1e-9
    assert np.all(np.diff(values) >= 0)
    # bag time, not the recorded 5 s; the last tick is bag time at the end of the playback, which
    # a stall of the player delays (wall time): 10 s of room
    assert values.min() >= times[0] and values.max() <= times[-1] + 10e9
    assert values.max() >= times[-1] - 0.1e9


def test_by_stamp_times_the_replay_by_the_header_stamps(ros, listener, bag):
    """The bag's states are stamped 10 ms apart throughout; their log times pause 300 ms after
    message 59 and then run 5 ms apart. --by-stamp replays them 10 ms / R apart, both before and
    after (the log-time schedule's last 40 would be half that)."""
    directory, times, js_data, _, _ = bag
    listener.subscribe('/joint_states', JointState)
    listener.start()
    out = run_to_end(ros, str(directory), '--topics', 'joint_states', '--by-stamp',
                     '--rate', '2', '--wait-for-subscribers', '10')
    assert 'timed by header stamps' in out, out
    wait_until(lambda: len(listener.data('/joint_states')) >= len(js_data))
    assert listener.data('/joint_states') == js_data
    stamps = [T0 + i * 10_000_000 for i in range(len(js_data))]
    sent = listener.sent('/joint_states')
    assert_schedule(sent, stamps, rate=2.0)
    assert_schedule(sent[60:], stamps[60:], rate=2.0)


def test_loop_repeats_until_interrupted(ros, listener, bag):
    directory, _, js_data, _, _ = bag
    listener.subscribe('/joint_states', JointState)
    listener.start()
    proc = ros.start(PLAY, str(directory), '--loop', '--rate', '4', '--topics', '/joint_states',
                     '--wait-for-subscribers', '10')
    wait_until(lambda: len(listener.data('/joint_states')) > len(js_data) + 10, timeout=20)
    out = ros.stop(proc, signal.SIGINT)
    assert proc.returncode == 0, out
    got = listener.data('/joint_states')
    assert got[:len(js_data)] == js_data
    assert got[len(js_data):len(js_data) + 10] == js_data[:10]


def test_bad_bag_is_a_one_line_error(ros, tmp_path, bag):
    (tmp_path / 'empty').mkdir()
    for args in ([str(tmp_path / 'missing')], [str(tmp_path / 'empty')],
                 [str(bag[0]), '--topics', '/not_there'],
                 [str(bag[0]), '--by-stamp'],  # the commands have no header stamp
                 # lockstep: answers that bag_play itself replays, states it does not replay,
                 # nobody publishing the answers
                 [str(bag[0]), '--wait-for', 'effort_controller/commands'],
                 [str(bag[0]), '--topics', '/clock', '--wait-for', '/answers'],
                 [str(bag[0]), '--topics', '/joint_states', '--wait-for', '/answers',
                  '--wait-for-subscribers', '0.5']):
        proc = ros.start(PLAY, *args)
        out = ros.stop(proc, timeout=30) if proc.wait(timeout=30) is not None else ''
        assert proc.returncode == 1
        lines = [line for line in out.splitlines() if 'error' in line]
        assert len(lines) == 1 and lines[0].startswith('bag_play: error: '), out
