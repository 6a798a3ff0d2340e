"""itae_report on bags: the offline numbers equal the run's, and match paper 000's eq. (12)."""
from dataclasses import replace
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.wire import float64_multi_array, joint_state
from tvsl_control.bag.from_run import write_run_bag
from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.sim.scenario import load_scenario


def test_offline_cdr_encoder_is_read_by_rclpy():
    raw = joint_state.encode(3_000_000_005, ['joint1', 'j2'], [1.0, 2.0], [3.0, 4.0], [])
    m = deserialize_message(raw, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (3, 5)
    assert list(m.name) == ['joint1', 'j2'] and list(m.velocity) == [3.0, 4.0] and not m.effort
    a = deserialize_message(float64_multi_array.encode([1.0, -2.5]), Float64MultiArray)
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
        assert j['itae'] == pytest.approx(dz.itae(d.A, d.e0, d.c_f, horizon=6.0), rel=1.5e-4)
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
    doc = json.loads(out.stdout)  # '--json -': stdout is the document alone, the table on stderr
    assert out.stderr.startswith('motion 1 of 1') and 'ITAE' in out.stderr, out.stderr
    assert doc['joints'][0]['velocity_ok'] is False  # joint 1 rides 2 rad/s
    assert doc['joints'][1]['velocity_ok'] is True


@pytest.mark.parametrize('content, message', [
    (b'', 'empty or truncated to nothing (0 bytes)'),
    (b'\x89MCAP0\r\n', 'empty or truncated to nothing (8 bytes)'),  # the magic only
    (b'\x89MCAP0\r\n' + b'\x00' * 7, 'empty or truncated to nothing (15 bytes)'),
    (b'not an mcap file at all', 'not an MCAP file (bad magic)')])
def test_report_of_a_corrupt_bag_is_one_line_and_nonzero(tmp_path, content, message):
    """The README's reliability row: one line on stderr naming the bag, the file and what is
    wrong with it, in the README's words, and exit 2."""
    bag = tmp_path / 'bad'
    bag.mkdir()
    (bag / 'bad_0.mcap').write_bytes(content)
    out = _report(bag)
    assert (out.returncode, out.stdout) == (2, ''), out
    assert out.stderr == f'itae_report: {bag}: {bag / "bad_0.mcap"}: {message}\n', out.stderr


def test_report_names_a_corrupt_file_once(tmp_path):
    (tmp_path / 'bad.mcap').write_bytes(b'not an mcap file at all')
    out = _report(tmp_path / 'bad.mcap')
    assert out.returncode == 2 and out.stderr.count('bad.mcap') == 1, out.stderr


def test_c_f_without_limits_is_refused_with_the_rule(run_bag):
    """--c-f alone would give no design (it needs the limits): refused, not ignored."""
    _, path, _ = run_bag
    out = _report(path, '--c-f', '1,2')
    assert out.returncode == 2 and '--v-max and/or --a-max' in out.stderr, out.stderr
    assert 'Traceback' not in out.stderr


def test_report_of_a_missing_bag(tmp_path):
    out = _report(tmp_path / 'nope')
    assert out.returncode == 2 and 'Traceback' not in out.stderr


# ------------------------------------------------------------------ the streamed report

from tvsl_control import report as rp  # noqa: E402
from tvsl_control.bag.writer import BagWriter  # noqa: E402
from tvsl_control.core.sim import metrics as M  # noqa: E402
from tvsl_control.core.sim.metrics import MetricsAccumulator, evaluate  # noqa: E402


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


def _run_doc(r, names, window=0.02):
    """The report of a simulated run as the join defines its rows, computed from the run's
    arrays (not through the join): row k's torque is r.u[k] (the effort of state k+1), the
    last row's the one before it (it has no successor)."""
    u = r.u.copy()
    u[-1] = u[-2]
    run = rp.run_from_sim(replace(r, u=u), names)
    return rp.report(run, window=window)


@pytest.mark.parametrize('window_messages', [1, 50, 10**7])
def test_streamed_report_equals_the_run(run_bag, window_messages):
    r, path, _ = run_bag
    got = rp.summarize_bag(path, window_messages=window_messages)
    assert len(got) == 1 and got[0].cause == 'first'
    _same_doc(_run_doc(r, ['joint1', 'joint2']), rp.report(got[0]))


def test_a_bags_motion_is_the_same_result_type_as_a_simulated_one(run_bag):
    """One result type for a motion (issue 26): runs_from_bag gives each motion as a
    SimResult, the type simulate returns, with the arrays of the run the bag was written from
    (row k's torque: the effort of state k+1) and its joints named."""
    from tvsl_control.core.sim.result import SimResult
    r, path, _ = run_bag
    runs = rp.runs_from_bag(path)
    assert len(runs) == 1 and type(runs[0]) is SimResult is type(r)
    got, want = runs[0], rp.run_from_sim(r, ['joint1', 'joint2'])
    assert got.names == want.names == ('joint1', 'joint2')
    assert got.t0 == pytest.approx(want.t0, abs=1e-9)
    np.testing.assert_allclose(got.t, want.t, rtol=0, atol=1e-9)
    for f in ('q', 'dq', 'q_d', 'dq_d', 's', 'c', 'gain'):
        np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
    np.testing.assert_array_equal(got.u[:-1], r.u[:-1])
    _same_doc(rp.report(got), _run_doc(r, ['joint1', 'joint2']))


def _lockstep_like_bag(path, seed=5, restart_at=None, target_at=None):
    """A bag with what the join must get right at window seams: states re-sent (same stamp
    twice), states without an answer, answers logged several messages after their state,
    a reference repeated, an effort that is NaN in a state; small chunks; a motion message
    at each motion start. With `restart_at`, stamps start again from 0 there (a restarted
    plant); with `target_at`, a motion message at that state (a new target set live).

    Returns the path and the expected motions, computed here from what was written (not by
    the join): [(start stamp, e0, metrics)]."""
    rng = np.random.default_rng(seed)
    names = ['a', 'b', 'c']
    events = []                       # (log_ns, topic, data)
    n = 900
    answered = 0
    epochs = [[]]                     # per epoch: [(stamp, q, dq, effort, q_d, dq_d)]
    starts = []                       # (epoch, stamp) of each motion start
    for k in range(n):
        if k == restart_at:
            epochs.append([])
        stamp = (k if restart_at is None or k < restart_at else k - restart_at) * 2_000_000
        log = 10_000_000_000 + k * 2_000_000
        q, dq, u = rng.normal(size=(3, 3))
        if k % 97 == 5:
            u[1] = np.nan
        state = joint_state.encode(stamp, names, q, dq, u)
        events.append((log, '/joint_states', state))
        if k % 53 == 7:
            events.append((log + 100, '/joint_states', state))    # re-sent
        if k % 41 == 11 and k not in (restart_at, target_at):
            continue                                               # never answered
        q_d, dq_d = rng.normal(size=(2, 3))
        ref = joint_state.encode(stamp, names, q_d, dq_d)
        epochs[-1].append((stamp, q, dq, u, q_d, dq_d))
        # logged up to 8 states late, in the order answered (one publisher, FIFO)
        answered = max(answered + 1, log + int(rng.integers(1, 8)) * 2_000_000 + 500)
        if k in (0, restart_at, target_at):
            starts.append((len(epochs) - 1, stamp))
            events.append((answered - 1, '/smc_controller/motion',
                           joint_state.encode(stamp, names, q - q_d, dq - dq_d)))
        events.append((answered, '/smc_controller/reference', ref))
        if k % 61 == 3:
            answered += 10
            events.append((answered, '/smc_controller/reference', ref))
    events.sort(key=lambda e: e[0])
    with BagWriter(path, chunk_size=3000) as bag:
        for topic in ('/joint_states', '/smc_controller/reference', '/smc_controller/motion'):
            bag.add_topic(topic, 'sensor_msgs/msg/JointState')
        for log, topic, data in events:
            bag.write(topic, data, log)
    want = []
    for i, (ep, start) in enumerate(starts):
        nxt = starts[i + 1] if i + 1 < len(starts) else None
        rows = [r for r in epochs[ep] if r[0] >= start
                and (nxt is None or nxt[0] != ep or r[0] < nxt[1])]
        st = np.array([r[0] for r in rows])
        q, dq, eff, q_d, dq_d = (np.array([r[j] for r in rows]) for j in range(1, 6))
        u = np.vstack((eff[1:], eff[-1:]))  # the next row's effort; the last: the row before's
        t = st * 1e-9 - start * 1e-9
        want.append((start, q[0] - q_d[0], evaluate(t, q, dq, q_d, dq_d, u)))
    return path, want


def _check_motions(got, want):
    assert len(got) == len(want)
    for g, (start, e0, m) in zip(got, want):
        assert g.t0 == start * 1e-9
        np.testing.assert_array_equal(g.e0, e0)
        for f in ('max_abs_velocity', 'max_abs_acceleration', 'final_abs_error',
                  'largest_rise', 'max_abs_torque'):
            np.testing.assert_array_equal(getattr(g.metrics, f), getattr(m, f), err_msg=f)
        # sums: equal up to their order of summation (windows split them)
        np.testing.assert_allclose(g.metrics.itae, m.itae, rtol=1e-12)
        np.testing.assert_allclose(g.metrics.chattering, m.chattering, rtol=1e-12)
        assert g.metrics.duration == m.duration


@pytest.mark.parametrize('window_messages', [1, 64, 10**7])
@pytest.mark.parametrize('case', [{}, {'restart_at': 500}, {'target_at': 300},
                                  {'restart_at': 600, 'target_at': 250}])
def test_join_at_window_seams_and_motion_starts(tmp_path, window_messages, case):
    path, want = _lockstep_like_bag(tmp_path / 'seams', **case)
    got = rp.summarize_bag(path, window_messages=window_messages)
    _check_motions(got, want)
    assert [g.cause for g in got][0] == 'first'
    if 'restart_at' in case:
        assert 'restart' in [g.cause for g in got]
    if 'target_at' in case:
        assert 'motion topic' in [g.cause for g in got]


def test_itae_report_json_per_motion_and_motion_option(tmp_path):
    path, want = _lockstep_like_bag(tmp_path / 'three', restart_at=600, target_at=250)
    res = _report(path, '--json', tmp_path / 'all.json')
    assert res.returncode == 0, res.stderr
    assert res.stdout.count('motion ') >= 3 and 'motion 3 of 3' in res.stdout
    doc = json.loads((tmp_path / 'all.json').read_text())
    assert [m['start'] for m in doc['motions']] == [w[0] * 1e-9 for w in want]
    assert [m['motion'] for m in doc['motions']] == [1, 2, 3]
    res = _report(path, '--motion', '2', '--json', tmp_path / 'two.json')
    assert res.returncode == 0, res.stderr
    two = json.loads((tmp_path / 'two.json').read_text())
    assert 'motions' not in two and two == doc['motions'][1]
    assert two['t0'] == two['start'] == want[1][0] * 1e-9
    # a sum: equal to the expectation up to its order of summation
    assert two['joints'][0]['itae'] == pytest.approx(want[1][2].itae[0], rel=1e-12)
    res = _report(path, '--motion', '4')
    assert res.returncode == 2 and 'holds 3 motions' in res.stderr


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


def test_a_name_that_becomes_ambiguous_is_refused(tmp_path):
    """'joint_states' means /arm1/joint_states until /arm2/joint_states appears: the join
    refuses the name with a clear error (not a report on the windows before)."""
    names = ['a']
    with BagWriter(tmp_path / 'two_arms', chunk_size=2000) as bag:
        for topic in ('/arm1/joint_states', '/arm2/joint_states', '/smc_controller/reference'):
            bag.add_topic(topic, 'sensor_msgs/msg/JointState')
        for k in range(200):
            stamp, log = k * 2_000_000, 10**10 + k * 2_000_000
            bag.write('/arm1/joint_states', joint_state.encode(stamp, names, [k], [0.0], [1.0]), log)
            if k >= 100:
                bag.write('/arm2/joint_states',
                          joint_state.encode(stamp, names, [-5.0], [0.0], [2.0]), log + 1)
            bag.write('/smc_controller/reference', joint_state.encode(stamp, names, [0.0], [0.0]),
                      log + 2)
    for wm in (64, 10**7):
        with pytest.raises(rp.ReportError, match="no topic 'joint_states': ambiguous"):
            rp.summarize_bag(tmp_path / 'two_arms', window_messages=wm)


def _motion_specs(rate=1000):
    """Three motions (two targets live, then a restarted plant) of 1.5 s each at `rate`."""
    from benchmarks.bagfile import MotionSpec
    n = int(1.5 * rate)
    T_ns = 1_000_000_000 // rate
    return [MotionSpec(0, n, (0.5, -0.3, 0.05), (0.0, 0.0, 0.0)),
            MotionSpec(n * T_ns, n, (-0.4, 0.2, -0.02), (0.3, -0.1, 0.1)),
            MotionSpec(0, n, (0.25, 0.25, 0.01), (-0.2, 0.4, 0.0))]


@pytest.mark.parametrize('motion_topic', [True, False])
def test_each_motion_equals_that_motion_recorded_alone(tmp_path, motion_topic):
    """A bag of three motions (new target live, restart) reports what each bag of one motion
    reports: ITAE to 1e-9 relative (sums split differently), peaks bit for bit. Without the
    motion topic the boundaries come from the reference jump and the stamps going back."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from benchmarks.bagfile import write_motions_bag
    specs = _motion_specs()
    write_motions_bag(tmp_path / 'all', specs, motion_topic=motion_topic)
    got = rp.summarize_bag(tmp_path / 'all', window_messages=500)
    assert [g.cause for g in got] == ['first', 'motion topic' if motion_topic
                                      else 'new reference', 'restart']
    if motion_topic:  # the motion messages, read by a reader we did not write
        with open(next((tmp_path / 'all').glob('*.mcap')), 'rb') as fh:
            msgs = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, list(m.position))
                    for _, ch, _, m in make_reader(fh, decoder_factories=[DecoderFactory()])
                    .iter_decoded_messages(topics=['/smc_controller/motion'])]
        assert [s for s, _ in msgs] == [int(g.t0 * 1e9) for g in got]
        np.testing.assert_allclose([p for _, p in msgs], [g.e0 for g in got], rtol=0, atol=0)
    for i, spec in enumerate(specs):
        write_motions_bag(tmp_path / f'm{i}', [spec], motion_topic=motion_topic)
        alone, = rp.summarize_bag(tmp_path / f'm{i}')
        g = got[i]
        assert (g.t0, g.samples) == (alone.t0, alone.samples) and g.samples == spec.samples
        np.testing.assert_array_equal(g.e0, alone.e0)
        for f in ('max_abs_velocity', 'max_abs_acceleration', 'final_abs_error',
                  'largest_rise', 'max_abs_torque'):
            np.testing.assert_array_equal(getattr(g.metrics, f), getattr(alone.metrics, f), f)
        np.testing.assert_allclose(g.metrics.itae, alone.metrics.itae, rtol=1e-9)
        assert g.metrics.duration == alone.metrics.duration


def test_a_smooth_reference_is_one_motion(tmp_path):
    """No motion topic and a sinusoid reference (paper 001's tracking): no false boundary."""
    from benchmarks.bagfile import write_pipeline_bag
    write_pipeline_bag(tmp_path / 'sine', duration=20.0, check=5)
    got = rp.summarize_bag(tmp_path / 'sine', window_messages=1000)
    assert len(got) == 1 and got[0].samples == 20000


def test_plot_envelope_is_the_min_and_max_of_each_column(tmp_path):
    """--plot's bounded figures: per bin of the time axis, the envelope holds exactly the
    minimum and maximum of the samples in it (computed here with a mask per bin), for pieces
    fed in any split; the windowed acceleration's too (against metrics.windowed_acceleration)."""
    from tvsl_control.envelope import Envelopes
    from tvsl_control.join import MotionStart, Rows
    rng = np.random.default_rng(3)
    m, n, cols = 20000, 2, 50
    stamp = np.arange(m, dtype=np.int64) * 1_000_000 + 5_000_000_000
    q, dq, q_d, dq_d, u, s = rng.normal(size=(6, m, n))
    t = stamp * 1e-9 - stamp[0] * 1e-9
    env = Envelopes([0], [t[-1]], [m], columns=cols)
    env.start(MotionStart(0, int(stamp[0]), 'first'), ('a', 'b'))
    for lo, hi in zip([0, 7, 3000, 3001], [7, 3000, 3001, m]):
        sl = slice(lo, hi)
        env.add(Rows(stamp[sl], q[sl], dq[sl], q_d[sl], dq_d[sl], u[sl], s[sl], s[sl], s[sl]))
    env.end()
    out = env.arrays()
    w = t[-1] / cols
    ta, dde = M.windowed_acceleration(t, dq - dq_d)
    for key, (x, y) in out.items():
        xs, ys = {'q': (t, q), 'e': (t, q - q_d), 'de': (t, dq - dq_d), 'u': (t, u),
                  's': (t, s), 'q_d': (t, q_d), 'dde': (ta, dde)}[key]
        b = np.minimum((xs / w).astype(int), cols - 1)
        assert len(x) == 2 * cols
        for k in range(cols):
            np.testing.assert_array_equal(y[2 * k], ys[b == k].min(axis=0), err_msg=key)
            np.testing.assert_array_equal(y[2 * k + 1], ys[b == k].max(axis=0), err_msg=key)


def test_plot_of_a_bag_of_several_motions(tmp_path):
    from benchmarks.bagfile import write_motions_bag
    write_motions_bag(tmp_path / 'all', _motion_specs())
    res = _report(tmp_path / 'all', '--plot', tmp_path / 'p')
    assert res.returncode == 0, res.stderr
    assert len(list((tmp_path / 'p').glob('*.png'))) == 6
    res = _report(tmp_path / 'all', '--plot', tmp_path / 'p2', '--motion', '3', '--c-f', '1',
                  '--v-max', '2', '--a-max', '4')
    assert res.returncode == 0, res.stderr
    assert 'motion 3 of 3' in res.stdout and 'design' in res.stdout
    assert len(list((tmp_path / 'p2').glob('*.png'))) == 6
