"""Two motions in one recorded bag, through DDS: arm_sim, smc_controller and mcap_recorder as
processes, a new target set live through the set_parameters service (what `ros2 param set`
does), then itae_report on the bag: two motion rows, starting where the controller said."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from conftest import REPO
from test_nodes import CTL, PAPER000, SIM, Params, Probe, stamp_ns, wait_until


def _motion_messages(bag):
    """The bag's smc_controller/motion messages, read with rosbags (not our reader)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/smc_controller/motion']
        assert conns and conns[0].msgtype == 'sensor_msgs/msg/JointState'
        return [store.deserialize_cdr(raw, c.msgtype)
                for c, _, raw in reader.messages(connections=conns)]


# its waits: 3 x 60 s for the nodes and motions, 300 s for the report (pytest.ini: 300)
@pytest.mark.timeout(3 * 60 + 300 + 60)
def test_a_live_new_target_is_a_second_motion_row(ros, tmp_path):
    probe = Probe()
    refs = probe.collect(JointState, 'smc_controller/reference')
    motions = probe.collect(JointState, 'smc_controller/motion')
    params = Params(probe, 'smc_controller')
    probe.start()
    try:
        bag = tmp_path / 'bag'
        rec = ros.start('tvsl_control.nodes.mcap_recorder', '--ros-args', '-p', f'output:={bag}')
        ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000,
                        '-p', 'state_timeout:=1000000')
        node = probe.node
        # the recorder (default topics) and the probe listen to the controller's topics
        wait_until(lambda: node.count_subscribers('/smc_controller/motion') >= 2
                   and node.count_subscribers('/smc_controller/reference') >= 2, 60.0,
                   'the recorder')
        # lockstep: arm_sim holds state 0 until the controller and the recorder subscribe
        sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'duration:=0.0',
                        '-p', 'wait_for_subscribers:=2')
        wait_until(lambda: len(refs) > 500, 60.0, 'the first motion to run')
        r = params.set('target_positions', [0.5, 0.2])
        assert r.successful, r.reason
        wait_until(lambda: sum(tuple(m.position) == (0.5, 0.2) for _, m in refs) > 500, 60.0,
                   'the second motion to run')
        sim_out = ros.stop(sim)
        ctl_out = ros.stop(ctl, signal.SIGTERM)
        rec_out = ros.stop(rec)
        assert 'Traceback' not in sim_out + ctl_out + rec_out, sim_out + ctl_out + rec_out
    finally:
        probe.close()
    live = [stamp_ns(m) for _, m in motions]
    assert len(live) == 2
    recorded = _motion_messages(bag)
    assert [stamp_ns(m) for m in recorded] == live
    res = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.itae_report', str(bag),
                          '--params-file', PAPER000, '--json', str(tmp_path / 'r.json')],
                         capture_output=True, text=True, cwd=str(REPO), timeout=300)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / 'r.json').read_text())
    assert len(doc['motions']) == 2 and 'motion 2 of 2' in res.stdout
    assert [m['cause'] for m in doc['motions']] == ['first', 'motion topic']
    assert [round(m['start'] * 1e9) for m in doc['motions']] == live
    for m, msg in zip(doc['motions'], recorded):
        # e(0) of each row is the controller's own e(0) (the same doubles subtracted)
        assert [j['e0'] for j in m['joints']] == list(msg.position)
    # the second motion is judged against its own design: e(0) from where the first one was
    assert doc['motions'][1]['joints'][0]['A'] != doc['motions'][0]['joints'][0]['A']
    # ... and it is the controller's: the rates it logged at each start (a start while moving
    # included: core/design/moving_start.py), to the log's 9 digits
    logged = [float(x) for x in re.findall(r'design joint\d: e0 = \S+ rad, A = (\S+) 1/s\^2',
                                            ctl_out)]
    reported = [j['A'] for m in doc['motions'] for j in m['joints']]
    assert len(logged) == len(reported) == 4, ctl_out
    assert reported == pytest.approx(logged, rel=1e-8)
    assert np.isfinite(doc['motions'][1]['joints'][0]['itae_closed_form'])
