"""The nodes' lean hot path: the rclpy-bound codecs (tvsl_control/nodes/codecs.py) against
rclpy's serializer, and the lean spin loop (nodes/executor.py) serving subscriptions, timers
and services."""
from __future__ import annotations

import random
import time

import pytest
import rclpy
import rclpy.node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from tvsl_control.nodes import codecs, executor


def random_joint_state(rng: random.Random) -> JointState:
    m = JointState()
    m.header.stamp.sec = rng.randrange(-2**31, 2**31)
    m.header.stamp.nanosec = rng.randrange(0, 10**9)
    m.header.frame_id = ''.join(rng.choice('abé_') for _ in range(rng.randrange(0, 6)))
    m.name = [''.join(rng.choice('jointé_12') for _ in range(rng.randrange(0, 9)))
              for _ in range(rng.randrange(0, 5))]
    for field in ('position', 'velocity', 'effort'):
        setattr(m, field, [rng.uniform(-1e3, 1e3) for _ in range(rng.randrange(0, 5))])
    return m


def test_codecs_match_rclpy_bit_for_bit_in_values():
    enc, dec = codecs.encoders(), codecs.decoders()
    rng = random.Random(7)
    for i in range(1500):
        m = random_joint_state(rng)
        raw = enc.joint_state(m)
        assert deserialize_message(raw, JointState) == m
        for data in (raw, serialize_message(m)):
            v = dec.joint_state(data)
            assert v.header.stamp == m.header.stamp and v.header.frame_id == m.header.frame_id
            assert v.name == list(m.name)
            assert (v.position, v.velocity, v.effort) == (m.position, m.velocity, m.effort)
        f = Float64MultiArray(data=[rng.uniform(-1, 1) for _ in range(rng.randrange(0, 5))])
        f.layout.data_offset = rng.randrange(0, 4)
        if i % 5 == 0:  # a layout: not the fast path, still exact
            f.layout.dim = [MultiArrayDimension(label='x', size=len(f.data), stride=1)]
        assert deserialize_message(enc.float64_array(f), Float64MultiArray) == f
        v = dec.float64_array(serialize_message(f))
        assert list(v.data) == list(f.data) and v.layout == f.layout
        c = Clock()
        c.clock.sec, c.clock.nanosec = rng.randrange(0, 2**31), rng.randrange(0, 10**9)
        assert deserialize_message(enc.clock(c), Clock) == c
        assert dec.clock(serialize_message(c)) == c


def test_decoder_hands_bad_bytes_to_rclpy():
    dec = codecs.decoders()
    good = serialize_message(random_joint_state(random.Random(1)))
    # rclpy's own error for a truncated message (RMWError, a RuntimeError), not any exception
    with pytest.raises(RuntimeError, match='failed to deserialize ROS message'):
        dec.joint_state(good[:len(good) // 2])


def test_executor_switch(monkeypatch):
    monkeypatch.setenv('TVSL_EXECUTOR', 'default')
    assert not executor.lean_enabled()
    assert executor.state_qos().reliability == ReliabilityPolicy.RELIABLE
    monkeypatch.setenv('TVSL_EXECUTOR', 'lean')
    assert executor.state_qos().reliability == ReliabilityPolicy.BEST_EFFORT
    for kind in ('events', 'single'):       # rclpy's executors, everything else as lean
        monkeypatch.setenv('TVSL_EXECUTOR', kind)
        assert executor.lean_enabled()
        assert executor.state_qos().reliability == ReliabilityPolicy.BEST_EFFORT
    monkeypatch.setenv('TVSL_EXECUTOR', 'fast')
    with pytest.raises(ValueError, match='lean, events, single, default'):
        executor.executor_kind()


def test_each_executor_kind_is_the_executor_it_names(monkeypatch):
    """events: rclpy's EventsExecutor; single and default: its SingleThreadedExecutor;
    lean: the LeanExecutor."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node('kind_under_test', context=ctx)
        got = {}
        for kind in executor.EXECUTOR_KINDS:
            monkeypatch.setenv('TVSL_EXECUTOR', kind)
            ex = executor.make_executor(node)
            got[kind] = type(ex).__name__
            ex.spin_once(timeout_sec=0.01)
            ex.remove_node(node)
            ex.shutdown()
        assert got == {'lean': 'LeanExecutor', 'events': 'EventsExecutor',
                       'single': 'SingleThreadedExecutor',
                       'default': 'SingleThreadedExecutor'}
        node.destroy_node()

        # mcap_recorder (its class, also when run as __main__) subscribes raw, which
        # EventsExecutor fails on: under events it keeps a SingleThreadedExecutor
        class McapRecorder(rclpy.node.Node):
            pass
        rec = McapRecorder('recorder_kind_under_test', context=ctx)
        monkeypatch.setenv('TVSL_EXECUTOR', 'events')
        ex = executor.make_executor(rec)
        assert type(ex).__name__ == 'SingleThreadedExecutor'
        ex.shutdown()
        rec.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_lean_executor_serves_subscriptions_timers_and_services(ros):
    ctx_a, ctx_b = rclpy.Context(), rclpy.Context()
    for ctx in (ctx_a, ctx_b):
        rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node('lean_under_test', context=ctx_a)
        node.declare_parameter('gain', 1.0)
        got, raw, ticks = [], [], []
        node.create_subscription(JointState, 'js', got.append, QoSProfile(depth=100))
        node.create_subscription(Float64MultiArray, 'cmd', lambda d, info: raw.append(d),
                                 QoSProfile(depth=100), raw=True)
        node.create_timer(0.02, lambda: ticks.append(time.monotonic()))
        ex = executor.LeanExecutor(node, slow_period=0.05)
        peer = rclpy.create_node('lean_peer', context=ctx_b)
        pub_js = codecs.FastPublisher(peer.create_publisher(JointState, 'js', 100),
                                    codecs.encoders().joint_state)
        pub_cmd = peer.create_publisher(Float64MultiArray, 'cmd', 100)
        deadline = time.monotonic() + 20.0
        while pub_js.get_subscription_count() < 1 or pub_cmd.get_subscription_count() < 1:
            ex.spin_once(0.01)
            assert time.monotonic() < deadline, 'no match'
        time.sleep(0.3)
        sent = [random_joint_state(random.Random(i)) for i in range(20)]
        for m in sent:
            pub_js.publish(m)
            pub_cmd.publish(Float64MultiArray(data=[1.0, 2.0]))
        client = AsyncParameterClient(peer, 'lean_under_test')
        exec_b = rclpy.executors.SingleThreadedExecutor(context=ctx_b)
        exec_b.add_node(peer)
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.set_parameters([Parameter('gain', value=2.5)])
        while (len(got) < len(sent) or len(raw) < len(sent) or not future.done()
               or len(ticks) < 5):
            ex.spin_once(0.01)
            exec_b.spin_once(0.0)
            assert time.monotonic() < deadline, (len(got), len(raw), future.done(), len(ticks))
        for v, m in zip(got, sent):  # decoded views, in order, with rclpy's field types
            assert isinstance(v, codecs.JointStateView)
            assert v.header.stamp == m.header.stamp and v.name == list(m.name)
            assert v.position == m.position and v.effort == m.effort
        assert all(isinstance(r, bytes) for r in raw)
        assert future.result().results[0].successful
        assert node.get_parameter('gain').value == 2.5
        assert ex.taken >= 2 * len(sent)
        ex.shutdown()
        exec_b.shutdown()
        node.destroy_node()
        peer.destroy_node()
    finally:
        for ctx in (ctx_a, ctx_b):
            ctx.try_shutdown()


def test_lean_executor_over_nodes_of_one_context(ros):  # ros: a domain of its own
    """Several nodes of one context (nodes/compose.py) in one wait set: a message published
    in one node's callback is taken by the next node in the same pass (Fast DDS delivers
    inside the process in the publisher's thread), and while messages keep coming without a
    pause the timers still run (a full pass every FULL_PASS_PERIOD)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        a = rclpy.create_node('lean_a', context=ctx)
        b = rclpy.create_node('lean_b', context=ctx)
        pongs, ticks, pong_times = [], [], []
        ping_pub = b.create_publisher(Float64MultiArray, 'ping', 10)
        pong_pub = a.create_publisher(Float64MultiArray, 'pong', 10)
        a.create_subscription(Float64MultiArray, 'ping',  # the lean loop hands over views
                              lambda m: pong_pub.publish(Float64MultiArray(data=list(m.data))),
                              QoSProfile(depth=10))
        looping = [False]

        def on_pong(msg):
            pongs.append(msg)
            pong_times.append(time.monotonic())
            if looping[0]:
                ping_pub.publish(Float64MultiArray(data=list(msg.data)))  # never pauses
        b.create_subscription(Float64MultiArray, 'pong', on_pong, QoSProfile(depth=10))
        a.create_timer(0.01, lambda: ticks.append(time.monotonic()))
        ex = executor.LeanExecutor([a, b])
        deadline = time.monotonic() + 10.0
        while ping_pub.get_subscription_count() < 1 or pong_pub.get_subscription_count() < 1:
            ex.spin_once(0.01)
            assert time.monotonic() < deadline, 'no match inside the process'
        ex.spin_once(0.0)
        ping_pub.publish(Float64MultiArray(data=[1.0]))
        ex.spin_once(1.0)  # one pass: ping taken by a, its pong taken by b
        assert len(pongs) == 1 and list(pongs[0].data) == [1.0]
        looping[0] = True
        ping_pub.publish(Float64MultiArray(data=[2.0]))
        ticks.clear()
        pong_times.clear()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            ex.spin_once(0.05)
        # the timer's 10 ms periods while the ping-pong flowed without a pause (from its first
        # to its last pong, however fast this host passes them): at least a fifth of them
        # ticked; with no full pass while messages flow there would be none. (Measured here:
        # ~20 000 pongs in the 0.5 s, 49 ticks.)
        print(f'{len(pongs)} pongs, {len(ticks)} ticks')
        assert len(pong_times) >= 20, 'the ping-pong did not flow'
        first, last = pong_times[0], pong_times[-1]
        flowing = [t for t in ticks if first <= t <= last]
        periods = (last - first) / 0.01
        assert periods >= 10, 'the ping-pong stopped early'
        assert len(flowing) >= max(1, periods / 5), (len(flowing), periods)
        ex.shutdown()
        a.destroy_node()
        b.destroy_node()
    finally:
        ctx.try_shutdown()
