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
    # eq. (12) from the design module, not the report's own closed-form column: the README's
    # "ITAE within 0.01 % of eq. (12)" for the discrete TVSL at 2 ms (measured -9.8e-5 on
    # joint 2, +9.7e-6 on joint 1)
    c = sc.controller
    lines = dz.design_lines(r.q[0] - r.q_d[0], c['tvsl.v_max'], c['tvsl.a_max'], c['tvsl.c_f'])
    for j, d in zip(doc['joints'], lines):
        assert j['itae'] == pytest.approx(dz.itae(d.A, d.e0, d.c_f, horizon=6.0), rel=1e-4)
        assert j['itae_closed_form'] == pytest.approx(dz.itae(d.A, d.e0, d.c_f, horizon=6.0),
                                                      rel=1e-12)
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


# ------------------------------------------------------------------ the streamed report

from tvsl_control import report as rp  # noqa: E402
from tvsl_control.bag.reader import read_bag  # noqa: E402
from tvsl_control.bag.writer import BagWriter  # noqa: E402
from tvsl_control.core import metrics as M  # noqa: E402
from tvsl_control.core.metrics import MetricsAccumulator, evaluate  # noqa: E402


def _same_doc(a, b, rel=1e-12):
    assert [j['name'] for j in a['joints']] == [j['name'] for j in b['joints']]
    assert (a['samples'], a['t0'], a['duration']) == (b['samples'], b['t0'], b['duration'])
    for ja, jb in zip(a['joints'], b['joints']):
        assert set(ja) == set(jb)
        for k, v in ja.items():
            if isinstance(v, float) and not math.isnan(v):
                # ITAE and chattering are sums: equal up to the order of summation
                assert jb[k] == pytest.approx(v, rel=rel, abs=1e-300), k
            else:
                assert jb[k] == v or (math.isnan(v) and math.isnan(jb[k])), k


def _refuse_whole_reads(monkeypatch):
    """From here on, a streamed report that falls back to reading the bag whole fails."""
    def refuse(*a, **k):
        raise AssertionError('the streamed report read the bag whole')
    monkeypatch.setattr(rp, 'read_bag', refuse)


def _eager(path, window=0.02):
    with read_bag(path) as bag:
        return rp.report(rp.run_from_bag(bag), window=window)


@pytest.mark.parametrize('window_messages', [1, 50, 10**7])
def test_streamed_report_equals_the_whole_run(run_bag, window_messages, monkeypatch):
    _, path, _ = run_bag
    want = _eager(path)
    _refuse_whole_reads(monkeypatch)
    got = rp.report(rp.summarize_bag(path, window_messages=window_messages))
    _same_doc(want, got)


def _lockstep_like_bag(path, seed=5, restart_at=None):
    """A bag with what the join must get right at window seams: states re-sent (same stamp
    twice), states without an answer, answers logged several messages after their state,
    a reference repeated, an effort that is NaN in a state; small chunks. With
    `restart_at`, a second motion whose stamps start again from 0 (two arm_sim runs)."""
    rng = np.random.default_rng(seed)
    names = ['a', 'b', 'c']
    events = []                       # (log_ns, topic, data)
    n = 900
    answered = 0
    for k in range(n):
        stamp = (k if restart_at is None or k < restart_at else k - restart_at) * 2_000_000
        log = 10_000_000_000 + k * 2_000_000
        q, dq, u = rng.normal(size=(3, 3))
        if k % 97 == 5:
            u[1] = np.nan
        state = cdr.joint_state(stamp, names, q, dq, u)
        events.append((log, '/joint_states', state))
        if k % 53 == 7:
            events.append((log + 100, '/joint_states', state))    # re-sent
        if k % 41 == 11:
            continue                                               # never answered
        ref = cdr.joint_state(stamp, names, rng.normal(size=3), rng.normal(size=3))
        # logged up to 8 states late, in the order answered (one publisher, FIFO)
        answered = max(answered + 1, log + int(rng.integers(1, 8)) * 2_000_000 + 500)
        events.append((answered, '/smc_controller/reference', ref))
        if k % 61 == 3:
            answered += 10
            events.append((answered, '/smc_controller/reference', ref))
    events.sort(key=lambda e: e[0])
    with BagWriter(path, chunk_size=3000) as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        bag.add_topic('/smc_controller/reference', 'sensor_msgs/msg/JointState')
        for log, topic, data in events:
            bag.write(topic, data, log)
    return path


@pytest.mark.parametrize('window_messages', [1, 64, 10**7])
def test_streamed_join_at_window_seams(tmp_path, window_messages, monkeypatch):
    path = _lockstep_like_bag(tmp_path / 'seams')
    want = _eager(path)
    assert want['samples'] > 800
    _refuse_whole_reads(monkeypatch)
    _same_doc(want, rp.report(rp.summarize_bag(path, window_messages=window_messages)))


def test_a_bag_the_stream_cannot_join_is_read_whole(tmp_path, monkeypatch):
    """Two motions in one bag (stamps start again): the stream gives way to the whole-bag
    join, so the numbers are still run_from_bag's."""
    path = _lockstep_like_bag(tmp_path / 'two', restart_at=500)
    want = _eager(path)
    whole = []
    real = rp.read_bag
    monkeypatch.setattr(rp, 'read_bag', lambda *a, **k: whole.append(1) or real(*a, **k))
    got = rp.report(rp.summarize_bag(path, window_messages=64))
    assert whole == [1]
    _same_doc(want, got)


def test_itae_report_streams_without_plot_and_gives_the_same_numbers(run_bag, tmp_path):
    _, path, sc = run_bag
    docs = []
    for extra in ([], ['--plot', tmp_path / 'plots']):
        out = tmp_path / f'r{len(docs)}.json'
        res = _report(path, '--params-file', sc.path, '--json', out, *extra)
        assert res.returncode == 0, res.stderr
        docs.append(json.loads(out.read_text()))
    _same_doc(docs[1], docs[0])


def test_metrics_accumulator_equals_evaluate_for_any_split():
    rng = np.random.default_rng(2)
    m = 4000
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, m))
    q, dq, q_d, dq_d, u = rng.normal(size=(5, m, 2))
    u[rng.integers(0, m, 20)] = np.nan
    want = evaluate(t, q, dq, q_d, dq_d, u)
    for cuts in ([], [1], [1, 2, 3], sorted(rng.choice(np.arange(1, m), 30, replace=False))):
        acc = MetricsAccumulator()
        for lo, hi in zip([0, *cuts], [*cuts, m]):
            s = slice(lo, hi)
            acc.add(t[s] - t[0], q[s] - q_d[s], dq[s] - dq_d[s], u[s])
        got = acc.result()
        assert acc.samples == m
        for f in ('max_abs_velocity', 'max_abs_acceleration', 'final_abs_error',
                  'largest_rise', 'max_abs_torque'):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
        np.testing.assert_allclose(got.itae, want.itae, rtol=1e-13)
        np.testing.assert_allclose(got.chattering, want.chattering, rtol=1e-13)
        assert got.duration == want.duration
    # evaluate is the accumulator with one piece: hold it to the separate whole-array forms
    tau, e, de = t - t[0], q - q_d, dq - dq_d
    np.testing.assert_array_equal(want.max_abs_torque, np.nanmax(np.abs(u), axis=0))
    _, dde = M.windowed_acceleration(tau, de)
    np.testing.assert_array_equal(want.max_abs_acceleration, np.max(np.abs(dde), axis=0))
    np.testing.assert_array_equal(want.itae, M.itae(tau, e))
    np.testing.assert_array_equal(want.largest_rise, M.largest_rise(e))
    np.testing.assert_array_equal(want.chattering, np.nansum(np.abs(np.diff(u, axis=0)), axis=0))
    np.testing.assert_array_equal(want.max_abs_velocity, np.max(np.abs(de), axis=0))
    np.testing.assert_array_equal(want.final_abs_error, np.abs(e[-1]))


def test_a_name_that_becomes_ambiguous_is_refused_as_whole(tmp_path):
    """'joint_states' means /arm1/joint_states until /arm2/joint_states appears: the whole-bag
    join refuses the name, so the streamed one must too (not report the windows before)."""
    names = ['a']
    with BagWriter(tmp_path / 'two_arms', chunk_size=2000) as bag:
        for topic in ('/arm1/joint_states', '/arm2/joint_states', '/smc_controller/reference'):
            bag.add_topic(topic, 'sensor_msgs/msg/JointState')
        for k in range(200):
            stamp, log = k * 2_000_000, 10**10 + k * 2_000_000
            bag.write('/arm1/joint_states', cdr.joint_state(stamp, names, [k], [0.0], [1.0]), log)
            if k >= 100:
                bag.write('/arm2/joint_states',
                          cdr.joint_state(stamp, names, [-5.0], [0.0], [2.0]), log + 1)
            bag.write('/smc_controller/reference', cdr.joint_state(stamp, names, [0.0], [0.0]),
                      log + 2)
    with pytest.raises(rp.ReportError, match="no topic 'joint_states'"):
        _eager(tmp_path / 'two_arms')
    with pytest.raises(rp.ReportError, match="no topic 'joint_states'"):
        rp.summarize_bag(tmp_path / 'two_arms', window_messages=64)
