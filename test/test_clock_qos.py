"""smc_controller's command QoS (keep-last 1, qos_overrides honoured), the sim clock jumping
back, and arm_sim's absolute /clock -- real processes over DDS (the `ros` fixture)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from tvsl_control.core.params import build_law
from tvsl_control.core.scenario import load_scenario

from test_lifecycle import MS, Plant
from test_nodes import PAPER000, Params, Probe, joint_state, wait_until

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
