"""The whole pipeline as a user runs it: tvsl_demo's three processes, the bag, the report, replay.

- The bag is read back with rosbags (neither this package's reader nor the mcap writer library)
  and its joint_states stream equals, message for message, what a subscriber received live.
- itae_report on that bag matches eq. (12) and gives the design's A and t_f.
- bag_play replays the bag into a second recorder; the report of the replay equals the original.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from conftest import REPO
from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.sim.scenario import load_scenario
from test_nodes import Probe, stamp_ns

DURATION = 3.0  # simulated seconds of paper 000's example


def _report(bag, out_json):
    out = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.itae_report', str(bag),
                          '--params-file', 'config/paper000_tvsl.yaml', '--json', str(out_json)],
                         capture_output=True, text=True, cwd=str(REPO))
    assert out.returncode == 0, out.stderr
    return json.loads(out_json.read_text())


def _rosbags_joint_states(bag):
    store = get_typestore(Stores.ROS2_JAZZY)
    rows = []
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/joint_states']
        assert conns and conns[0].msgtype == 'sensor_msgs/msg/JointState'
        for conn, _, raw in reader.messages(connections=conns):
            m = store.deserialize_cdr(raw, conn.msgtype)
            rows.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                         list(m.name), np.array(m.position), np.array(m.velocity),
                         np.array(m.effort)))
    return rows


@pytest.fixture(scope='module')
def demo_run(ros_module, tmp_path_factory):
    """One demo (three processes, lockstep) that both tests read: neither writes into it (the
    replay goes to its own directory), so each asserts on the same run it would have made
    itself -- the second demo run was 40-50 s of a make test under load (profile of issue 14)."""
    ros, tmp_path = ros_module, tmp_path_factory.mktemp('pipeline')
    probe = Probe()
    live = probe.collect(JointState, '/joint_states')
    probe.start()
    try:
        out = tmp_path / 'demo'
        proc = ros.start('tvsl_control.cli.tvsl_demo', 'paper000', '--law', 'tvsl_discrete',
                         '--duration', str(DURATION), '--output', str(out),
                         '--wait-for-subscribers', '3', cwd=str(REPO))  # + this probe
        text, _ = proc.communicate(timeout=240)
        assert proc.returncode == 0, text
    finally:
        probe.close()
    return out, live, text


def test_demo_bag_is_what_was_received_and_its_report_matches_eq12(demo_run, tmp_path):
    out, live, text = demo_run
    bag = out / 'bag'
    recorded = _rosbags_joint_states(bag)
    received = [(stamp_ns(m), list(m.name), np.array(m.position), np.array(m.velocity),
                 np.array(m.effort)) for _, m in live]
    # lockstep re-sends may repeat state 0 on both sides; compare the streams as sent
    assert len(recorded) == len(received) >= int(DURATION / 0.002) + 1
    for a, b in zip(recorded, received):
        assert a[0] == b[0] and a[1] == b[1]
        for x, y in zip(a[2:], b[2:]):
            np.testing.assert_array_equal(x, y)
    doc = json.loads((out / 'report.json').read_text())
    # eq. (12) from the design module (not the report's own column), for e(0) of the recorded
    # first state: the README's "within 0.01 %" of the discrete TVSL (in-process over 3 s:
    # +6.3e-6 / -8.1e-5; the lockstep nodes compute the same run)
    sc = load_scenario('paper000')
    c = sc.controller
    e0 = recorded[0][2] - np.asarray(c['target_positions'])
    lines = dz.design_lines(e0, c['tvsl.v_max'], c['tvsl.a_max'], c['tvsl.c_f'])
    for j, A, d in zip(doc['joints'], (1.1072, 3.8197), lines):
        assert round(j['A'], 4) == A
        # the README's "within 0.015 % of eq. (12)"
        assert j['itae'] == pytest.approx(dz.itae(d.A, d.e0, d.c_f, horizon=doc['duration']),
                                          rel=1.5e-4)
        assert doc['duration'] == pytest.approx(DURATION, abs=1e-9)
        assert j['velocity_ok'] and j['acceleration_ok']
    _assert_the_figures(out / 'plots', n_joints=2)
    assert 'ITAE' in text


#: plots.py's figures (paper 000's Figs. 2-4, paper 001's Figs. 2-8), as the report names them
FIGURES = ('positions', 'errors', 'velocities', 'accelerations', 'torques', 'sliding')


def _assert_the_figures(plots, n_joints):
    """Exactly the six figures, each a real PNG (read back with Pillow) of 7.5 in x
    (2.3 n + 0.6) in at 110 dpi (plots._panels, save_figure), with a measured curve drawn on
    it: matplotlib's C0 (#1f77b4) on more than 100 pixel rows (measured 156-399 on the demo's
    figures; the same figures of a run that never moves: 2), and more than 15 kB (measured
    39-60 kB; of a run that never moves 26-31 kB)."""
    from PIL import Image
    assert sorted(p.name for p in plots.iterdir()) == sorted(f'{f}.png' for f in FIGURES)
    size = (round(7.5 * 110), round((2.3 * n_joints + 0.6) * 110))
    for name in FIGURES:
        path = plots / f'{name}.png'
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', path
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.format == 'PNG' and im.size == size, (path, im.size)
            rgb = np.asarray(im.convert('RGB'), dtype=int)
        rows = int(np.all(np.abs(rgb - (0x1f, 0x77, 0xb4)) <= 40, axis=-1).any(axis=1).sum())
        print(f'{name}: {path.stat().st_size} B, {im.size}, C0 on {rows} rows')
        assert rows > 100, (path, rows)
        assert path.stat().st_size > 15_000, path


def test_replay_of_the_bag_reports_the_same_itae(demo_run, ros, tmp_path):
    out, _, _ = demo_run
    original = _report(out / 'bag', tmp_path / 'a.json')
    replay = tmp_path / 'replay'
    rec = ros.start('tvsl_control.nodes.mcap_recorder', '--ros-args', '-p', f'output:={replay}',
                    '-p', 'topics:=[joint_states, smc_controller/reference, smc_controller/sliding]')
    play = ros.start('tvsl_control.nodes.bag_play', str(out / 'bag'), '--rate', '4',
                     '--topics', '/joint_states', '/smc_controller/reference',
                     '/smc_controller/sliding', '--wait-for-subscribers', '30')
    text, _ = play.communicate(timeout=120)
    assert play.returncode == 0, text
    rec_out = ros.stop(rec)
    assert 'wrote' in rec_out, rec_out
    again = _report(replay, tmp_path / 'b.json')
    for a, b in zip(original['joints'], again['joints']):
        assert b['itae'] == pytest.approx(a['itae'], rel=1e-12)
        assert b['max_abs_acceleration'] == pytest.approx(a['max_abs_acceleration'], rel=1e-12)
    assert again['samples'] == original['samples']
