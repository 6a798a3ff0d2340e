"""A bag of trajectories end to end: `tvsl_demo scara_trajectories` (the three nodes, lockstep,
and its planner sending the scenario's three trajectories on smc_controller/joint_trajectory).

- the recorder's bag holds the trajectories as the scenario file gives them (read back with
  mcap + mcap-ros2-support's decoder; the file read here with plain yaml), stamped one after
  another where the previous one ends;
- itae_report's JSON gives each trajectory (a motion per take-in) the rms and peak |q - q_d|
  per joint that this file computes from the bag's joint_states and ~/reference, read with
  rosbags; the text table shows them; the q-against-q_d figure is written.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from conftest import REPO

CONFIG = REPO / 'config' / 'paper001_dtsmc_trajectories.yaml'
DURATION = 3.0  # s: the third trajectory (2.4 s to 3.6 s) cut at half, still its own motion


@pytest.fixture(scope='module')
def demo(ros_module, tmp_path_factory):
    out = tmp_path_factory.mktemp('trajdemo') / 'demo'
    proc = ros_module.start('tvsl_control.cli.tvsl_demo', 'scara_trajectories', '--duration',
                            str(DURATION), '--output', str(out), cwd=str(REPO))
    text, _ = proc.communicate(timeout=300)
    print(text)
    assert proc.returncode == 0, text
    return out, text


def _stamp(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _rosbags(bag, topic):
    """{stamp [ns]: message} of `topic` (the first copy of a stamp: lockstep re-sends)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, topic
        for conn, _, raw in reader.messages(connections=conns):
            m = store.deserialize_cdr(raw, conn.msgtype)
            out.setdefault(_stamp(m), m)
    return out


def test_the_bag_holds_the_trajectories_as_sent_one_after_another(demo):
    out, text = demo
    spec = yaml.safe_load(CONFIG.read_text())['tvsl_demo']['ros__parameters']
    got = []
    (mcap,) = (out / 'bag').glob('*.mcap')
    with open(mcap, 'rb') as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=['/smc_controller/joint_trajectory']):
            got.append(msg)
    assert [len(m.points) for m in got] == [len(spec[n]['time_from_start'])
                                            for n in spec['trajectories']]
    motions = sorted(_rosbags(out / 'bag', '/smc_controller/motion'))
    assert motions == [0, 1_200_000_000, 2_400_000_000], motions
    for k, (name, m) in enumerate(zip(spec['trajectories'], got)):
        want = spec[name]
        n = len(want['joint_names'])
        assert list(m.joint_names) == want['joint_names']
        for i, p in enumerate(m.points):
            assert list(p.positions) == want['positions'][i * n:(i + 1) * n]
            for key in ('velocities', 'accelerations'):
                assert list(getattr(p, key)) == (want[key][i * n:(i + 1) * n] if key in want
                                                 else []), (name, key)
            t = round(want['time_from_start'][i] * 1e9)
            assert (p.time_from_start.sec, p.time_from_start.nanosec) == divmod(t, 10**9)
        # the first at stamp 0 (the next state), each next where the previous one ends: its
        # take-in (the motion on smc_controller/motion) plus its last time_from_start
        prev = spec[spec['trajectories'][k - 1]] if k else None
        assert _stamp(m) == (motions[k - 1] + round(prev['time_from_start'][-1] * 1e9)
                             if k else 0)
    assert 'trajectory sweep: 2 points over 1.2 s, stamped 1.200 s, taken in at 1.200 s' in text


def test_report_gives_each_trajectory_s_tracking_error_per_joint(demo):
    out, text = demo
    doc = json.loads((out / 'report.json').read_text())
    js = _rosbags(out / 'bag', '/joint_states')
    ref = _rosbags(out / 'bag', '/smc_controller/reference')
    starts = sorted(_rosbags(out / 'bag', '/smc_controller/motion'))
    stamps = np.array(sorted(set(js) & set(ref)))
    assert len(doc['motions']) == len(starts) == 3
    for k, motion in enumerate(doc['motions']):
        assert motion['start'] == starts[k] * 1e-9 and motion['tracking'] is True
        end = starts[k + 1] if k + 1 < len(starts) else np.inf
        mine = stamps[(stamps >= starts[k]) & (stamps < end)]
        names = list(ref[mine[0]].name)
        e = np.array([np.array(js[s].position) - np.array(ref[s].position) for s in mine])
        assert motion['samples'] == len(mine)
        for i, j in enumerate(motion['joints']):
            assert j['name'] == names[i]
            rms, peak = np.sqrt(np.mean(e[:, i] ** 2)), np.abs(e[:, i]).max()
            assert j['rms_error'] == pytest.approx(rms, rel=1e-12, abs=1e-15), (k, j['name'])
            assert j['max_abs_error'] == peak, (k, j['name'])
            assert 0 < j['rms_error'] < 1e-3  # docs/user-guide.md: 'rms |e| under 1e-3'
            # the text table: the same numbers, in the tracking columns
            assert f'{j["rms_error"]:>11.3e}{j["max_abs_error"]:>11.3e}' in text
    assert text.count('rms|e|') == 3
    png = out / 'plots' / 'positions.png'  # q against q_d per joint
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 20_000


def test_a_trajectory_section_of_the_wrong_shape_is_refused_naming_it(tmp_path, capsys):
    from tvsl_control.cli.demo_planner import load_trajectories
    from tvsl_control.cli.tvsl_demo import main
    from tvsl_control.core.sim.scenario import ScenarioError
    doc = yaml.safe_load(CONFIG.read_text())
    doc['tvsl_demo']['ros__parameters']['sweep']['positions'].pop()
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match=r'tvsl_demo\.sweep\.positions has 5 values, 2 '
                                            r'points of 3 joints need 6'):
        load_trajectories(bad)
    # tvsl_demo says so before starting anything; and --compose is refused for trajectories
    assert main([str(bad), '--output', str(tmp_path / 'out')]) == 2
    assert main(['scara_trajectories', '--compose', '--output', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err
    assert 'sweep.positions has 5 values' in err and '--compose does not send' in err
    assert not (tmp_path / 'out').exists()
