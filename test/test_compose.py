"""The composed pipeline (tvsl_control.nodes.compose, ``tvsl_demo --compose``): the three nodes in
one process, tested as a real process over DDS.

- Its bag is the three-process bag: the same topics, the same messages in the same order, byte
  for byte (header stamps and data), read back with the mcap library (not this package's reader).
- Each node keeps its own parameters and services: a parameter set through the set_parameters
  service (what ``ros2 param set`` calls) reaches smc_controller inside the composed process, a
  refused one keeps the running value, and arm_sim and mcap_recorder answer on their own names.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from conftest import REPO
from test_nodes import Params, wait_until

DURATION = 1.0  # simulated seconds of paper 000's example (500 lockstep steps)


def mcap_messages(bag: Path) -> dict:
    """{topic: [CDR bytes, ...]} in log order, through the mcap library."""
    files = sorted(bag.glob('*.mcap'))
    assert len(files) == 1, files
    out = {}
    with open(files[0], 'rb') as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(bytes(message.data))
    return out


def once_per_stamp(messages: dict) -> dict:
    """The stamped topics (states, clock) without consecutive repeats of the same bytes."""
    for topic in ('/joint_states', '/clock'):
        seq = messages.get(topic, [])
        messages[topic] = [m for i, m in enumerate(seq) if i == 0 or m != seq[i - 1]]
    return messages


def _demo(ros, out: Path, *extra: str) -> str:
    proc = ros.start('tvsl_control.cli.tvsl_demo', 'paper000', '--duration', str(DURATION),
                     '--output', str(out), *extra, cwd=str(REPO))
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text[-3000:]
    return text


@pytest.mark.timeout(2 * 300 + 60)  # two demos of up to 300 s each (pytest.ini: 300)
def test_composed_bag_equals_three_processes(ros, tmp_path):
    """Lockstep is deterministic: whatever the layout, every state, command, reference,
    sliding record, clock and the final stop command are the same bytes in the same order."""
    _demo(ros, tmp_path / 'separate')
    text = _demo(ros, tmp_path / 'composed', '--compose')
    assert 'pipeline of 3 nodes in one process' in text, text[-2000:]
    log = (tmp_path / 'composed' / 'nodes.log').read_text()
    assert 'composed: 3 nodes, one process' in log
    # a state arm_sim re-sent (lockstep: no answer within its re-send wait, a loaded machine)
    # is recorded twice, the same bytes (the same stamp); each layout may re-send its own
    separate = once_per_stamp(mcap_messages(tmp_path / 'separate' / 'bag'))
    composed = once_per_stamp(mcap_messages(tmp_path / 'composed' / 'bag'))
    steps = int(round(DURATION / 0.002))
    assert set(composed) == set(separate) == {
        '/joint_states', '/effort_controller/commands', '/smc_controller/reference',
        '/smc_controller/sliding', '/smc_controller/motion', '/clock'}
    for topic in separate:
        assert len(composed[topic]) == len(separate[topic]), topic
        differ = [i for i, (a, b) in enumerate(zip(separate[topic], composed[topic])) if a != b]
        assert not differ, f'{topic}: {len(differ)} messages differ, first at {differ[0]}'
    # states 0..N, one answer each plus the controller's stop command at the end
    assert len(separate['/joint_states']) == steps + 1
    assert len(separate['/effort_controller/commands']) == steps + 2
    # the report of each bag ran (tvsl_demo) and says the same; the numbers to 1e-12 relative:
    # the report joins the topics in receive-time windows, and receive times differ between
    # the layouts, so its running sums may add the same terms in another grouping (last bits)
    a = json.loads((tmp_path / 'separate' / 'report.json').read_text())
    b = json.loads((tmp_path / 'composed' / 'report.json').read_text())
    assert_same(a, b)


def assert_same(a, b, path='report'):
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_same(a[k], b[k], f'{path}.{k}')
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f'{path}[{i}]')
    elif isinstance(a, float):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300), (path, a, b)
    else:
        assert a == b, path


def test_composed_parameters_through_the_service(ros, tmp_path):
    """`ros2 param set /smc_controller ...` on the composed process: accepted (an INTEGER for a
    double, as ros2 param sends `1`), refused with the rule named (the value stays), and the
    other two nodes are there under their own names with their own parameters."""
    from test_nodes import Probe
    probe = Probe()
    sliding = probe.collect(JointState, 'smc_controller/sliding')
    ctl = Params(probe, 'smc_controller')
    sim = Params(probe, 'arm_sim')
    rec = Params(probe, 'mcap_recorder')
    probe.start()
    try:
        proc = ros.start('tvsl_control.nodes.compose', '--sim', 'duration:=0.0',
                         '--recorder', f'output:={tmp_path / "bag"}', '--ros-args',
                         '--params-file', 'config/paper000_tvsl.yaml', cwd=str(REPO))
        wait_until(lambda: len(sliding) > 50, 120.0, 'the composed run to start')
        for client in (ctl, sim, rec):
            assert client.client.wait_for_services(timeout_sec=20.0)
        r = ctl.set('tvsl.gamma', [1, 2], Parameter.Type.INTEGER_ARRAY)
        assert r.successful, r.reason
        wait_until(lambda: tuple(sliding[-1][1].effort) == (1.0, 2.0), 20.0, 'the new gains')
        r = ctl.set('model_scale.inertia', 1, Parameter.Type.INTEGER)
        assert r.successful, r.reason
        assert ctl.get('model_scale.inertia').value == 1.0
        r = ctl.set('tvsl.gamma', [-1.0, 2.0])
        assert not r.successful and 'tvsl.gamma' in r.reason, r.reason
        assert ctl.value('tvsl.gamma') == [1.0, 2.0]
        # each node its own: arm_sim's sample_time, the recorder's output, not each other's
        assert sim.value('sample_time') == 0.002
        assert rec.value('output') == str(tmp_path / 'bag')

        def names(client):
            return set(client.names())
        assert 'law' in names(ctl) and 'law' not in names(sim) and 'output' in names(rec)
        text = ros.stop(proc, timeout=30.0)
        assert proc.returncode == 0, text[-3000:]
        assert 'stopped:' in text and 'wrote ' in text, text[-3000:]
    finally:
        probe.close()


def test_compose_refuses_a_malformed_node_argument(tmp_path):
    out = subprocess.run([sys.executable, '-m', 'tvsl_control.nodes.compose', '--sim',
                          'duration=1', '--ros-args'], capture_output=True, text=True,
                         cwd=str(REPO), timeout=120)
    assert out.returncode == 2
    assert "'duration=1': expected NAME:=VALUE" in out.stderr


def test_compose_names_the_node_and_rule_of_a_bad_parameter(ros, tmp_path):
    """A refused start-up value is one line naming the node and the parameter, exit 2, as the
    node alone gives it (no traceback)."""
    proc = ros.start('tvsl_control.nodes.compose', '--controller', 'law:=sideways',
                     '--recorder', f'output:={tmp_path / "bag"}', '--ros-args',
                     '--params-file', 'config/paper000_tvsl.yaml', cwd=str(REPO))
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 2, text[-2000:]
    assert 'smc_controller' in text and 'law' in text and 'sideways' in text, text[-2000:]
    assert 'Traceback' not in text
