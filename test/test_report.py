"""itae_report on bags: the offline numbers equal the run's, and match paper 000's eq. (12)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.bag import cdr
from tvsl_control.bag.from_run import write_run_bag
from tvsl_control.core import design as dz
from tvsl_control.core.scenario import load_scenario


def test_offline_cdr_encoder_is_read_by_rclpy():
    raw = cdr.joint_state(3_000_000_005, ['joint1', 'j2'], [1.0, 2.0], [3.0, 4.0], [])
    m = deserialize_message(raw, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (3, 5)
    assert list(m.name) == ['joint1', 'j2'] and list(m.velocity) == [3.0, 4.0] and not m.effort
    a = deserialize_message(cdr.float64_multi_array([1.0, -2.5]), Float64MultiArray)
    assert list(a.data) == [1.0, -2.5]


@pytest.fixture(scope='module')
def run_bag(tmp_path_factory):
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    r = sc.simulate(duration=6.0)
    path = tmp_path_factory.mktemp('bags') / 'paper000'
    write_run_bag(path, r, ['joint1', 'joint2'])
    return r, path, sc


def _report(*args):
    return subprocess.run([sys.executable, '-m', 'tvsl_control.cli.itae_report', *map(str, args)],
                          capture_output=True, text=True)


def test_report_of_a_bag_equals_the_run_and_eq12(run_bag, tmp_path):
    r, path, sc = run_bag
    out = _report(path, '--params-file', sc.path, '--json', tmp_path / 'r.json',
                  '--plot', tmp_path / 'plots')
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / 'r.json').read_text())
    m = r.metrics()
    assert [j['name'] for j in doc['joints']] == ['joint1', 'joint2']
    for i, j in enumerate(doc['joints']):
        # the bag holds the run's samples exactly: numbers agree to rounding
        assert j['itae'] == pytest.approx(m.itae[i], rel=1e-9)
        assert j['max_abs_velocity'] == pytest.approx(m.max_abs_velocity[i], rel=1e-12)
        assert j['max_abs_acceleration'] == pytest.approx(m.max_abs_acceleration[i], rel=1e-12)
        assert j['final_abs_error'] == pytest.approx(m.final_abs_error[i], rel=1e-12)
        assert j['velocity_ok'] and j['acceleration_ok'] and j['monotone']
        assert j['itae'] == pytest.approx(j['itae_closed_form'], rel=0.01)
    assert [round(j['A'], 4) for j in doc['joints']] == [1.1072, 3.8197]
    assert doc['duration'] == pytest.approx(6.0) and doc['t0'] == pytest.approx(0.0)
    assert 'ITAE' in out.stdout and 'ok ok ok' in out.stdout
    pngs = sorted(p.name for p in (tmp_path / 'plots').glob('*.png'))
    assert pngs == ['accelerations.png', 'errors.png', 'positions.png', 'sliding.png',
                    'torques.png', 'velocities.png']
    assert all((tmp_path / 'plots' / p).stat().st_size > 10_000 for p in pngs)


def test_report_flags_a_broken_constraint(run_bag, tmp_path):
    _, path, _ = run_bag
    out = _report(path, '--v-max', '1.5', '--a-max', '4', '--json', '-')
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout[out.stdout.index('{'):])
    assert doc['joints'][0]['velocity_ok'] is False  # joint 1 rides 2 rad/s
    assert doc['joints'][1]['velocity_ok'] is True


@pytest.mark.parametrize('content', [b'', b'not an mcap file at all', b'\x89MCAP0\r\n' + b'\x00' * 7])
def test_report_of_a_corrupt_bag_is_one_line_and_nonzero(tmp_path, content):
    bag = tmp_path / 'bad'
    bag.mkdir()
    (bag / 'bad_0.mcap').write_bytes(content)
    out = _report(bag)
    assert out.returncode != 0
    assert 'Traceback' not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_report_of_a_missing_bag(tmp_path):
    out = _report(tmp_path / 'nope')
    assert out.returncode == 2 and 'Traceback' not in out.stderr
