"""Timing faults of a loaded host (issue 24): the discrete TVSL degrades, never diverges.

The traces (core/sim/timing_trace.py) say per step which answer the plant holds and which states
the controller answers: three recorded on this machine in real time at 1 kHz beside two busy
loops (tvsl_control/data/timing), and synthetic ones (stale runs of 5-50 steps, a delay jumping
among 1-4 periods, bursts, a 50 ms controller stall, dropped answers). Paper 000's example with
its d(t), the law's defaults (inertia estimate on), the controller declaring command_delay 1.
"""
import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest

from tvsl_control.bag.timing_trace import trace_from_bag
from tvsl_control.bag.writer import BagWriter
from tools import readme_tables
from tvsl_control.core.sim import timing_trace as tt
from tvsl_control.core.control.delay import HoldLength
from tvsl_control.core.sim.loop import simulate
from tvsl_control.studies import delay as study
from tvsl_control.wire import float64_multi_array, joint_state


TASKS = study.timing_tasks()
README = Path(__file__).resolve().parents[1] / 'README.md'


@functools.lru_cache(maxsize=None)
def _reference(T):
    return study.timing_reference(T)


def _label(task):
    spec = task['trace']
    name = spec if isinstance(spec, str) else f"{spec[0]}-{spec[1].get('seed', '')}"
    return f"{name}-{task['sample_time'] * 1e3:g}ms" + ('-fixed' if task.get('gains') else '')


@pytest.mark.parametrize('task', TASKS, ids=[_label(t) for t in TASKS])
def test_timing_fault_rows(task):
    """Each timing row (studies/delay.py timing_tasks): no divergence, torque within twice the
    regular loop's peak, |e| at the end within 1 % of |e(0)|; ITAE within 10 % of eq. (12) under
    a recorded trace, within 2 % where at most 5 % of the steps are stale; and the README's row
    is this run's (the delay-timing section is held here, readme_tables.HELD_ELSEWHERE)."""
    row = study.run_one(**task)
    ref = _reference(task['sample_time'])
    name, bound = study.timing_target_of(task, row)
    if isinstance(task['trace'], str):
        trace = tt.load_trace(task['trace'])
        assert trace.sample_time == pytest.approx(task['sample_time'])
        assert trace.stale_share() > 0.5  # what makes them loaded-host traces
        assert name == 'loaded'
    assert not row['diverged']
    assert np.all(row['max_abs_torque'] <= study.TORQUE * ref['max_abs_torque']), row
    assert np.all(row['final_error_ratio'] <= study.FINAL), row
    assert np.all(np.abs(row['itae_ratio'] - 1.0) <= bound), row
    assert study.meets_timing(row, ref, bound)
    section = readme_tables.section(readme_tables.docs_text(), 'delay-timing')
    assert readme_tables.timing_line(task, row, ref) in section.split('\n')


def test_trace_of_per_answer_delays_is_command_delay_bit_for_bit():
    """simulate(command_timing=from_delays(d)) is simulate(command_delay=d): the trace replays
    arm_sim's schedule (late answers merged, the newest wins), not an approximation of it."""
    from tvsl_control.core.params.tables import build_law, build_plant
    from tvsl_control.studies.common import scenario
    sc = scenario('paper000', controller={'law': 'tvsl_discrete', 'command_delay': 1})
    setup = build_plant(sc.plant)
    d = np.random.default_rng(7).integers(0, 4, 501)
    runs = []
    for kw in ({'command_delay': d}, {'command_timing': tt.from_delays(d)}):
        law = build_law(sc.controller, q_start=setup.q0)
        runs.append(simulate(setup.model, law, sample_time=setup.sample_time, duration=1.0,
                             q0=setup.q0, disturbance=setup.disturbance, **kw))
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    np.testing.assert_array_equal(runs[0].u, runs[1].u)


def test_a_trace_no_plant_could_produce_is_refused():
    with pytest.raises(tt.TraceError, match='before its state'):
        tt.TimingTrace([0, 2, -1], [True, True, True])
    with pytest.raises(tt.TraceError, match='did not answer'):
        tt.TimingTrace([0, 1, -1], [False, True, True])
    with pytest.raises(tt.TraceError, match='keep holding'):
        tt.TimingTrace([0, -2], [True, True])


def test_fit_repeats_a_short_trace_into_a_valid_one():
    trace = tt.load_trace('loaded_1khz_a')
    long = trace.fit(3 * len(trace) + 5)
    assert len(long) == 3 * len(trace) + 5
    assert long.stale_share() == pytest.approx(trace.stale_share(), abs=0.02)
    np.testing.assert_array_equal(long.lag[:len(trace)], trace.lag)


def test_hold_length_reads_merges_and_gaps():
    """L = 1 for a command held one period each; a gap of G periods between answered states or
    an unchanged `applied` across states is a hold of that many periods, forgotten after."""
    h = HoldLength(1e-3)
    for k in range(5):
        assert h.update(k * 1e-3, [float(k)]) == 1.0
    assert h.update(11e-3, [5.0]) == 7.0          # a gap of 7 periods
    for k in range(12, 22):                        # the same torque held 10 periods more
        L = h.update(k * 1e-3, [5.0])
    assert L == 17.0
    for k in range(22, 80):
        L = h.update(k * 1e-3, [float(k)])
    assert 1.0 < L < 1.1                           # forgotten at 0.9 per period
    h2 = HoldLength(1e-3)
    for k in range(5):
        h2.update(k * 1e-3, None)                  # the law's own record: gaps only
    assert h2.value == 1.0


def _write_bag(path, trace, answers, names):
    """A bag as the recorder writes it for a run that followed `trace` (module docstring of
    bag/timing_trace.py): the torque held over step k in state k+1's effort."""
    held = trace.held()
    zero = np.zeros(len(names))
    with BagWriter(path) as bag:
        for topic, type_name in (('/joint_states', 'sensor_msgs/msg/JointState'),
                                 ('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray'),
                                 ('/smc_controller/reference', 'sensor_msgs/msg/JointState')):
            bag.add_topic(topic, type_name)
        for k in range(len(trace)):
            stamp = k * 1_000_000
            effort = zero if k == 0 or held[k - 1] < 0 else answers[held[k - 1]]
            bag.write('/joint_states', joint_state.encode(stamp, names, zero, zero, effort),
                      stamp + 1)
            if trace.answered[k]:
                bag.write('/smc_controller/reference',
                          joint_state.encode(stamp, names, zero, zero), stamp + 2)
                bag.write('/effort_controller/commands',
                          float64_multi_array.encode(answers[k]), stamp + 3)


def test_trace_from_bag_round_trip(tmp_path):
    """A bag written for a known trace gives that trace back (the last step's lag is not in a
    bag: no state after it carries its torque)."""
    N = 400
    trace = tt.bursts(N, 2, (2, 5), 0.4, seed=9)
    rng = np.random.default_rng(3)
    answers = {k: rng.normal(size=2) for k in range(N)}
    _write_bag(tmp_path / 'bag', trace, answers, ['j1', 'j2'])
    got = trace_from_bag(tmp_path / 'bag', 1e-3)
    np.testing.assert_array_equal(got.answered, trace.answered)
    np.testing.assert_array_equal(got.lag[:-1], trace.lag[:-1])
    assert math.isclose(got.sample_time, 1e-3)


def _timing_rows() -> list[list[str]]:
    body = readme_tables.section(readme_tables.docs_text(), 'delay-timing')
    return [[c.strip() for c in line.strip().strip('|').split('|')]
            for line in body.splitlines()[2:]]


def test_the_prose_under_the_table_is_the_tables():
    """docs/results.md under the delay-timing table: 'the recorded traces cost 2.3-6.0 % (joint
    2), without it 4.0-7.9 % ... 50 ms stalls once a second (5 % stale) +3.8 % at 1 ms, stale
    runs of up to 214 ms at 2 ms +146 % on joint 2 ... with 79.5 % of its steps stale': each
    figure from the printed rows (each row held against its run by test_timing_fault_rows), at
    the prose's digits. Fails if the prose said 2.2-6.0 % or 200 ms."""
    words = ' '.join(readme_tables.docs_text().split())
    num = r'([0-9]+(?:\.[0-9]+)?)'

    def find(pattern):
        m = re.search(re.escape(pattern).replace('NUM', num), words)
        assert m, f'the docs no longer say: {pattern}'
        return m.groups()
    lo, hi, lo_off, hi_off = find('With the inertia estimate the recorded traces cost NUM-NUM % '
                                  '(joint 2), without it NUM-NUM %, so it stays on by default.')
    stall_ms, stall_pct, stall_itae, stall_T, run_ms, run_T, run_itae = find(
        'What still costs ITAE is time without a fresh command: NUM ms stalls once a second '
        '(NUM % stale) +NUM % at NUM ms, stale runs of up to NUM ms at NUM ms +NUM % on joint 2')
    c_khz, c_stale = find('Trace c is this law\'s own run in real time at NUM kHz beside two busy '
                          'loops and a test run: it finished the motion with NUM % of its steps '
                          'stale.')
    c_trace = tt.load_trace('loaded_1khz_c')
    assert c_trace.sample_time == 1e-3 / float(c_khz)
    assert '2 busy loops and a test run beside: the default law after the fix' in c_trace.name
    rows = _timing_rows()
    itae2 = {(r[0], r[1]): float(r[5].split('/')[1]) for r in rows}

    def span(vals):
        return f'{min(vals):.1f}', f'{max(vals):.1f}'
    on = [v for (name, _), v in itae2.items() if name.startswith('recorded')
          and 'no inertia' not in name]
    off = [v for (name, _), v in itae2.items() if name.startswith('recorded')
           and 'no inertia' in name]
    assert len(on) == len(off) == 3
    assert span(on) == (lo, hi) and span(off) == (lo_off, hi_off), (on, off)
    (stall,) = [r for r in rows if r[0].startswith('stall ') and ' every ' in r[0]
                and r[1] == stall_T]
    every = int(re.search(r' every (\d+)', stall[0]).group(1))
    assert int(stall[3]) * float(stall_T) == float(stall_ms) and every * float(stall_T) == 1000
    assert f'{float(stall[2]):.0f}' == stall_pct
    assert f'{itae2[(stall[0], stall[1])]:.1f}' == stall_itae
    runs = [r for r in rows if r[0].startswith('stale runs') and r[1] == run_T]
    worst = max(runs, key=lambda r: itae2[(r[0], r[1])])
    assert int(worst[3]) * float(run_T) == float(run_ms), worst
    assert int(worst[3]) == max(int(r[3]) for r in runs)
    assert f'{itae2[(worst[0], worst[1])]:.0f}' == run_itae
    (c,) = [r for r in rows if r[0] == 'recorded loaded_1khz_c']
    assert c[2] == c_stale


def test_the_timing_targets_are_the_docs_words():
    """docs/results.md: 'Targets: no divergence, max |u| within twice the regular loop's, |e| at
    the end within 1 % of |e(0)|; ITAE within 10 % of eq. (12) under the recorded traces and
    within 2 % where at most 5 % of the steps are stale': the constants test_timing_fault_rows
    and the table's verdicts use. Fails if one changes alone (TORQUE 3, FINAL 0.02, ...)."""
    words = ' '.join(readme_tables.docs_text().split())
    m = re.search(r"Targets: no divergence, max \|u\| within twice the regular loop's, \|e\| at "
                  r"the end within ([0-9.]+) % of \|e\(0\)\|; ITAE within ([0-9.]+) % of eq\. "
                  r"\(12\) under the recorded traces and within ([0-9.]+) % where at most "
                  r"([0-9.]+) % of the steps are stale", words)
    assert m, 'the docs no longer state the timing targets'
    final, loaded, mild, share = (float(x) / 100 for x in m.groups())
    assert study.TORQUE == 2.0  # 'twice'
    assert (study.FINAL, study.TIMING_TARGETS['loaded'], study.TIMING_TARGETS['mild'],
            study.MILD_STALE) == pytest.approx((final, loaded, mild, share), rel=1e-12)
    assert study.TIMING_TARGETS['degraded'] == math.inf
