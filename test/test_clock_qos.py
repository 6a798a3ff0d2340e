"""smc_controller's command QoS (keep-last 1, qos_overrides honoured), the sim clock jumping
back, and arm_sim's absolute /clock -- real processes over DDS (the `ros` fixture)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from tvsl_control.core.params.tables import build_law
from tvsl_control.core.sim.scenario import load_scenario

from test_lifecycle import MS, Plant
from test_nodes import PAPER000, Params, Probe, joint_state, wait_until
from tools import readme_tables

CTL = 'tvsl_control.nodes.smc_controller'
SIM = 'tvsl_control.nodes.arm_sim'
CMD = '/effort_controller/commands'


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


def endpoint(infos, node='smc_controller'):
    got = [i for i in infos if i.node_name == node]
    assert len(got) == 1, infos
    return got[0].qos_profile


def test_command_qos_keep_last_1_reliable_and_qos_overrides(ros, probe, tmp_path):
    params = Params(probe, 'smc_controller')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000)
    assert params.client.wait_for_services(timeout_sec=20.0)
    # history and depth are not part of DDS discovery data (a remote endpoint shows history
    # UNKNOWN): the node's own read-only qos_overrides
    # parameters report the profile its publisher was created with
    assert params.value(f'qos_overrides.{CMD}.publisher.depth') == 1
    assert params.value(f'qos_overrides.{CMD}.publisher.history') == 'keep_last'
    assert params.value(f'qos_overrides.{CMD}.publisher.reliability') == 'reliable'
    wait_until(lambda: probe.node.get_publishers_info_by_topic(CMD), 10.0, 'publisher seen')
    qos = endpoint(probe.node.get_publishers_info_by_topic(CMD))
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    ros.stop(ctl)

    # a params file with qos_overrides changes both the command and the state endpoints
    f = tmp_path / 'qos.yaml'
    f.write_text(yaml.safe_dump({'smc_controller': {'ros__parameters': {'qos_overrides': {
        CMD: {'publisher': {'reliability': 'best_effort', 'depth': 3}},
        '/joint_states': {'subscription': {'reliability': 'reliable'}}}}}}))
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '--params-file', str(f))
    params = Params(probe, 'smc_controller')
    assert params.client.wait_for_services(timeout_sec=20.0)
    assert params.value(f'qos_overrides.{CMD}.publisher.depth') == 3

    def reliabilities():
        pubs = probe.node.get_publishers_info_by_topic(CMD)
        subs = [i for i in probe.node.get_subscriptions_info_by_topic('/joint_states')
                if i.node_name == 'smc_controller']
        if not pubs or not subs:
            return None
        return endpoint(pubs).reliability, subs[0].qos_profile.reliability
    wait_until(lambda: reliabilities() is not None, 10.0, 'endpoints seen')
    assert reliabilities() == (ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE)
    out = ros.stop(ctl)
    assert ctl.returncode == 0, out


def test_sim_clock_jumping_back_starts_a_new_motion(ros, probe):
    """use_sim_time (paper 000's file): the plant restarts, its clock and stamps from 0 again.
    Before, every state was dropped as older than the last answered one and the state timeout,
    counted in that same clock, never fired: the controller never answered again."""
    sc = load_scenario(PAPER000)
    plant = Plant(probe)
    clock = probe.node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000)  # use_sim_time: true

    def ask(k, q):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(k * 2 * MS, 1_000_000_000)
        clock.publish(msg)
        plant.k = k
        return plant.ask(q)

    wait_until(lambda: clock.get_subscription_count() > 0, 20.0, 'the controller on /clock')
    q0 = np.array([3.9269908169872414, 1.4959965017094252])
    law = build_law(sc.controller)
    law.start(0.0, q0 + 1e-4, np.zeros(2))
    for k in range(1, 40):  # a motion whose t0 is at stamp 2 ms
        q = q0 + 1e-4 * k
        u = ask(k, q)
        np.testing.assert_allclose(u, law.step((k - 1) * 2e-3, q, np.zeros(2)).u, rtol=1e-12)
    # restart: clock and stamps from 0, another position; a fresh motion answers at t = 0
    q1 = np.array([1.0, 0.5])
    law.start(0.0, q1, np.zeros(2))
    start = time.monotonic()
    u = ask(0, q1)
    np.testing.assert_allclose(u, law.step(0.0, q1, np.zeros(2)).u, rtol=1e-12)
    assert time.monotonic() - start < 10.0
    out = ros.stop(ctl)
    assert ', 2 motions' in out and 'restarted at stamp 0.000000 s' in out, out


def test_namespaced_arm_sim_publishes_the_absolute_clock(ros, probe):
    got = probe.collect(Clock, '/clock')
    relative = probe.collect(Clock, '/robot1/clock')
    probe.start()
    # runs until stopped: discovery can take longer than a short run (2.3-3 s measured for a
    # participant joining a domain where others were just SIGKILLed; a 2 s run once ended
    # before the probe matched it)
    sim = ros.start(SIM, '--ros-args', '-r', '__ns:=/robot1', '-p', 'publish_clock:=true',
                    '-p', 'lockstep:=false', '-p', 'duration:=0.0')
    wait_until(lambda: len(got) > 10, 30.0, '/clock from the namespaced arm_sim')
    out = ros.stop(sim)
    assert not relative, 'clock under the namespace'
    assert 'Traceback' not in out


def test_publishers_keep_the_history_the_readme_says(ros):  # ros: a domain of its own
    """README (reliability, the starved recorder): arm_sim's joint_states and /clock and
    smc_controller's reference and sliding keep the last 1000 messages, its commands keep the
    last 1 (its QoS paragraph). Read from the publishers of the two nodes built in this
    process from paper 000's file (depth is not in DDS discovery data: a remote reader cannot
    see it)."""
    import re

    import rclpy
    from rclpy.qos import HistoryPolicy

    from conftest import REPO
    from tvsl_control.nodes.arm_sim import ArmSim
    from tvsl_control.nodes.smc_controller import SmcController
    words = ' '.join(readme_tables.docs_text().split())
    keep = int(re.search(r"arm_sim's publishers \(joint_states, /clock\) and smc_controller's "
                         r"reference and sliding keep (\d+) \(", words)[1])
    commands = int(re.search(r'commands are keep-last (\d+) \(', words)[1])
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', PAPER000])
    try:
        sim, ctl = ArmSim(context=ctx), SmcController(context=ctx)
        depth = {p.topic_name: (p.qos_profile.history, p.qos_profile.depth)
                 for node in (sim, ctl) for p in node.publishers}
        print(depth)
        for topic in ('/joint_states', '/clock', '/smc_controller/reference',
                      '/smc_controller/sliding'):
            assert depth[topic] == (HistoryPolicy.KEEP_LAST, keep), topic
        assert depth[CMD] == (HistoryPolicy.KEEP_LAST, commands)
        for node in (sim, ctl):
            node.destroy_node()
    finally:
        ctx.try_shutdown()
