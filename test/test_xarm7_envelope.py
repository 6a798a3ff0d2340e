"""The delay envelope on a 7-joint URDF arm (docs/results.md, "The delay envelope on a 7-joint
URDF arm (xArm7)"; issue 27 item 2).

The generated table (readme_tables' delay-targets-urdf, 34 runs: ~16 s of one core) is held
row for row: every run recomputed to the last printed digit, every row's label checked against
the table's task list, every verdict against the docs' targets (test_envelope_targets). The prose around the table is read from the docs and held:
against the printed table (what it summarises), the recomputed runs, or a closed form (the
1.75 a_max of d(t) through the arm's inverse inertia, from Pinocchio's own parse of the URDF).
"""
from __future__ import annotations

import decimal
import functools
import math

import numpy as np
import pinocchio as pin

from test_envelope_targets import _find, _flat, _numbers, _rows, judge, readme_targets
from tools import readme_tables
from tvsl_control.core.design import tvsl_lines as design
from tvsl_control.core.dynamics.urdf_arm import example_robot_data_path
from tvsl_control.core.params.tables import build_plant
from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.studies import delay as study
from tvsl_control.studies.runner import run_many

ARM = study.URDF_ARM
SECTION = 'delay-targets-urdf'


def kind(t: dict) -> tuple:
    """What tells two rows of the table apart."""
    return (t['law'], t['delay'], float(t['kappa']), bool(t.get('jitter')), t.get('gains'),
            bool(t.get('disturbance', True)))


#: The rows recomputed: every row of the table, each kind once (law, d, D^/D, jitter, gains, d(t)):
#: ~16 s of one core, shared by this file's tests and test_delay's.
SAMPLE = [kind(t) for t in readme_tables.delay_targets_tasks(ARM)]
#: d = 3 on the arm ("the xArm7 still meets every target there at D^/D = 0.8"): the D^/D that
#: came nearest its target when the study's nine were measured (1.007 a_max against the tight
#: band's 1.05; ITAE +1.11 % against 2 %).
BEYOND = dict(law='tvsl_discrete', delay=3, kappa=0.8, arm=ARM)


@functools.lru_cache(maxsize=None)
def sample_runs() -> tuple[dict, dict]:
    """{row index in the table: run} of the SAMPLE, and the d = 3 run (test_delay shares them)."""
    tasks = readme_tables.delay_targets_tasks(ARM)
    index = {kind(t): i for i, t in enumerate(tasks)}
    assert len(index) == len(tasks), 'two rows of one kind'
    rows = [index[k] for k in SAMPLE]
    runs = run_many(study.run_one, [tasks[i] for i in rows] + [BEYOND], workers=2)
    return dict(zip(rows, runs[:-1])), runs[-1]


def table() -> list[str]:
    body = readme_tables.section(readme_tables.docs_text(), SECTION)
    assert body is not None
    return body.splitlines()


def test_the_tables_rows_are_what_the_code_gives():
    """Its head and every row's label (delay, tags, D^/D) are the task list's, in its order;
    every row is its recomputed run digit for digit. Fails on a change of any law,
    of the arm's scenario, of the study's figures or of the rows' formatting (e.g.
    studies.delay's SETTLE 0.03 -> 0.02 s)."""
    lines = table()
    tasks = readme_tables.delay_targets_tasks(ARM)
    assert tuple(lines[:2]) == readme_tables.DELAY_TARGETS_URDF_HEAD
    rows = lines[2:]
    assert len(rows) == len(tasks) == 34
    for line, t in zip(rows, tasks):
        d, k = readme_tables.delay_target_label(t)
        assert line.startswith(f'| {d} | {k} | '), (line, t)
    runs, _ = sample_runs()
    assert len(runs) == len(SAMPLE) == 34
    kinds = {kind(r) for r in runs.values()}
    assert {(k[0], k[1]) for k in kinds} == {(law, d) for law in ('tvsl', 'tvsl_discrete')
                                              for d in study.TARGET_DELAYS}
    for i, r in runs.items():
        assert len(r['itae_ratio']) == 7
        assert rows[i] == readme_tables.delay_target_line(r, worst=True), (i, r)


def _defaults(cells) -> bool:
    return '(' not in cells[0]


def test_the_defaults_meet_every_target_within_the_printed_itae():
    """'On the 7-joint arm the discrete TVSL with its defaults meets every target at d = 0, 1
    and 2, its ITAE within 0.8 % of eq. (12)': every defaults row of the printed table says
    'met' by the docs' targets on its figures, the worst ITAE printed rounds up to the prose's
    figure at its digit, and the recomputed runs (that worst row among them) meet the targets
    and the figure. Fails if the prose said 0.7 % or 0.9 %, or on a defaults run that misses (the
    inertia estimate off from d = 2)."""
    words = _flat(readme_tables.docs_text())
    d_lo, d_mid, d_hi, itae = _find(
        'On the 7-joint arm the discrete TVSL with its defaults meets every target at d = NUM, '
        'NUM and NUM, its ITAE within NUM % of eq. (12).', words)
    assert (d_lo, d_mid, d_hi) == study.TARGET_DELAYS
    t = readme_targets()
    rows = [c for c in _rows(SECTION) if _defaults(c)]
    assert len(rows) == 21 and {c[0].split()[0] for c in rows} == {'0', '1', '2'}
    assert all(c[6].endswith(': met') for c in rows), rows
    printed_worst = max(abs(_numbers(c[2])[0]) for c in rows)
    assert math.ceil(printed_worst * 10 - 1e-9) / 10 == itae, (printed_worst, itae)
    runs, _ = sample_runs()
    computed = [r for r in runs.values() if r['law'] == 'tvsl_discrete' and not r['gains']]
    worst = max(float(np.max(np.abs(r['itae_ratio'] - 1))) * 100 for r in computed)
    assert f'{worst:.2f}' == f'{printed_worst:.2f}' and worst <= itae
    for r in computed:
        name, _ = study.target_of(r)
        assert judge(t, name, r['diverged'], 100 * (r['itae_ratio'] - 1), r['velocity_ratio'],
                     r['acceleration_ratio'], r['largest_rise']), r


def test_without_the_inertia_estimate_d_t_misses_the_wrist():
    """'Without the inertia estimate it misses at d = 2 the acceleration peak of the wrist
    (joint 6) at D^/D = 0.5 and 0.8: with d(t) switched off the same runs meet the targets ...
    (peak torques at most 41 % of the URDF's in these runs)', on the four recomputed runs and
    the docs' targets: with d(t) each misses by joint 6's acceleration alone (every other
    figure within its target), without d(t) each meets; the peak torque over the URDF's
    effort limit, printed to the percent. Fails if these runs kept the inertia estimate
    (studies.delay FIXED_GAINS), or the prose printed 40 %."""
    words = _flat(readme_tables.docs_text())
    d, joint, k1, k2 = _find('Without the inertia estimate it misses at d = NUM the acceleration '
                             'peak of the wrist (joint NUM) at D^/D = NUM and NUM: with d(t) '
                             'switched off the same runs meet the targets', words)
    (torque,) = _find('(peak torques at most NUM % of the URDF\'s in these runs)', words)
    t = readme_targets()
    runs, _ = sample_runs()
    fixed = {(r['kappa'], r['disturbance']): r for r in runs.values() if r['gains'] == 'fixed'}
    assert set(fixed) == {(k, dist) for k in (k1, k2) for dist in (True, False)}
    limits = build_plant(load_scenario(ARM).plant).model.effort_limits
    assert np.all(np.isfinite(limits)) and np.all(limits > 0)
    peak = 0.0
    for (kappa, dist), r in fixed.items():
        assert r['delay'] == d
        name, _ = study.target_of(r)
        figures = (r['diverged'], 100 * (r['itae_ratio'] - 1), r['velocity_ratio'])
        met = judge(t, name, *figures, r['acceleration_ratio'], r['largest_rise'])
        assert met == (not dist), (kappa, dist, r)
        if dist:
            assert int(np.argmax(r['acceleration_ratio'])) + 1 == joint
            others = np.delete(r['acceleration_ratio'], int(joint) - 1)
            assert judge(t, name, *figures, others, r['largest_rise'])
        peak = max(peak, float(np.max(r['max_abs_torque'] / limits)))
    assert f'{100 * peak:.0f}' == f'{torque:.0f}', peak


def test_law_5_as_printed_misses_the_tight_band():
    """'Law (5) ... off the nominal model its ITAE is half or one and a half times eq. (12); at
    D^ = D it misses the acceleration bound (1.09-1.14 a_max, ...)': on every law (5) row
    printed (D^/D = 0.8: ITAE / J rounds to 0.5, 1.25: to 1.5; D^/D = 1: the worst joint's
    |dde| / a_max over d = 0, 1, 2 spans the prose's range at its digits, each above the
    docs' tight 1.05 a_max) and on the nine recomputed runs the same (the table's digits are
    held by the first test). Fails if law (5)'s gamma were sized for the inertia error too
    (gamma 10x d(t)'s amplitudes: the ITAE then no longer halves or adds half)."""
    words = _flat(readme_tables.docs_text())
    lo, hi = _find('at D^ = D it misses the acceleration bound (NUM-NUM a_max', words)
    assert 'off the nominal model its ITAE is half or one and a half times eq. (12)' in words
    ratio = {0.8: 0.5, 1.25: 1.5}
    bound = readme_targets()['tight']['acceleration']
    rows = [c for c in _rows(SECTION) if '(law (5))' in c[0]]
    assert len(rows) == 9
    at_one = []
    for cells in rows:
        kappa = float(cells[1])
        assert cells[6] == 'tight: MISSED', cells
        if kappa in ratio:
            assert round(1 + _numbers(cells[2])[0] / 100, 1) == ratio[kappa], cells
        else:
            at_one.append(_numbers(cells[4])[0])
    assert len(at_one) == 3 and min(at_one) > bound
    assert (f'{min(at_one):.2f}', f'{max(at_one):.2f}') == (f'{lo:.2f}', f'{hi:.2f}'), at_one
    runs, _ = sample_runs()
    law5 = [r for r in runs.values() if r['law'] == 'tvsl']
    assert len(law5) == 9
    for r in law5:
        worst = float(np.max(np.abs(r['itae_ratio'] - 1)))
        j = int(np.argmax(np.abs(r['itae_ratio'] - 1)))
        if r['kappa'] in ratio:
            assert round(float(r['itae_ratio'][j]), 1) == ratio[r['kappa']], r
        else:
            assert worst < 0.02 and lo - 0.005 <= np.max(r['acceleration_ratio']) < hi + 0.005, r


def test_the_arm_still_meets_every_target_at_d_3():
    """results.md on d = 3, beyond the envelope: '... the xArm7 still meets every target
    there', on the run nearest its target (BEYOND). Fails when from d = 3 the law with its
    inertia estimate took the fixed-gain loop's gains (AUTO_GAINS_DELAYED); it does not fail
    with d = 2's horizon or a prediction over 2 of the 3 commands in flight (the arm's margins
    at d = 3 are that wide)."""
    words = _flat(readme_tables.docs_text())
    assert 'at d = 3 (beyond the envelope asked for' in words
    (kappa,) = _find('the xArm7 still meets every target there at D^/D = NUM', words)
    _, r = sample_runs()
    assert r['kappa'] == kappa and r['delay'] == 3 and not r.get('jitter')
    name, _ = study.target_of(r)
    assert name == 'tight'
    assert judge(readme_targets(), name, r['diverged'], 100 * (r['itae_ratio'] - 1),
                 r['velocity_ratio'], r['acceleration_ratio'], r['largest_rise'])


def test_the_arms_scenario_and_its_disturbance_are_the_docs():
    """The paragraph before the table: e(0), v_max (odd joints velocity-limited, even ones
    acceleration-limited by the design of section 3), a_max, c_f, duration, T, the URDF's
    effort limits; and d(t) 'as strong relative to a_max as paper 000's': the worst joint's
    sum_j |D^-1(q0)|_ij A_j is 1.75 a_max there and here (joint 6), D from Pinocchio's own
    parse of the URDF (paper 000: the package's planar model), each A_i 0.286 rad/s^2 times the
    joint's effective inertia 1 / (D^-1(q0))_ii to the digits the scenario file prints A_i.
    In-process, no run. Fails on a changed amplitude, q(0) or a_max of config/xarm7_tvsl.yaml."""
    words = _flat(readme_tables.docs_text())
    (e_lo, e_hi, v_odd, v_even, a_max, c_f, duration, T) = _find(
        'e(0) = -NUM to -NUM rad per joint, v_max = NUM rad/s on the odd joints '
        '(velocity-limited lines, as paper 000\'s joint 1), NUM rad/s on the even ones '
        '(acceleration-limited, as its joint 2), a_max = NUM rad/s^2, c_f = NUM 1/s, NUM s at '
        'T = NUM ms, the URDF\'s effort limits', words)
    (paper, amp, here, joint) = _find(
        'there the worst joint\'s sum_j |D^-1(q0)|_ij A_j is NUM a_max; here A_i is NUM rad/s^2 '
        'times the joint\'s effective inertia 1 / (D^-1(q0))_ii, which gives NUM a_max on the '
        'worst joint (NUM', words)
    (carrier, carried) = _find('coupled through the arm\'s inertia (joint NUM carries NUM a_max '
                               'of it)', words)
    sc = load_scenario(ARM)
    ctl, plant = sc.controller, sc.plant
    q0 = np.asarray(plant['initial_positions'], float)
    e0 = q0 - np.asarray(ctl['target_positions'], float)
    np.testing.assert_allclose([e0.min(), e0.max()], [-e_hi, -e_lo], rtol=0, atol=1e-12)
    v = np.asarray(ctl['tvsl.v_max'], float)
    np.testing.assert_array_equal(v[0::2], v_odd)
    np.testing.assert_array_equal(v[1::2], v_even)
    assert ctl['tvsl.a_max'] == [a_max] and ctl['tvsl.c_f'] == [c_f]
    assert study.DURATION[ARM] == duration and plant['sample_time'] == ctl['sample_time'] == T / 1e3
    assert not plant.get('effort_limits') and not ctl.get('effort_limits')
    raw = pin.buildModelFromUrdf(example_robot_data_path(ctl['model'].split('/', 1)[1]))
    np.testing.assert_array_equal(raw.velocityLimit[1::2], v_even)  # the URDF's own
    branches = [x.branch for x in design.design_lines(e0, v, a_max, c_f)]
    assert all(b.startswith('v') for b in branches[0::2]) and set(branches[1::2]) == {'a'}
    p000 = load_scenario('paper000')
    pc = p000.controller
    p_branches = [x.branch for x in design.design_lines(
        np.subtract(p000.plant['initial_positions'], pc['target_positions']), pc['tvsl.v_max'],
        pc['tvsl.a_max'], pc['tvsl.c_f'])]
    assert p_branches[0].startswith('v') and p_branches[1] == 'a'

    # d(t) through the inverse inertia at q(0)
    p_setup = build_plant(p000.plant)
    Dinv = np.linalg.inv(p_setup.model.inertia(p_setup.q0))
    p_worst = np.abs(Dinv) @ np.asarray(p000.plant['disturbance.amplitude'], float) \
        / np.asarray(p000.controller['tvsl.a_max'], float)
    data = raw.createData()
    M = pin.crba(raw, data, q0)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    Minv = np.linalg.inv(M)
    A = np.asarray(plant['disturbance.amplitude'], float)
    worst = np.abs(Minv) @ A / a_max
    print(f'sum_j |D^-1|_ij A_j / a_max: paper 000 {p_worst.round(4)}, xArm7 {worst.round(4)}')
    assert f'{p_worst.max():.2f}' == f'{paper:.2f}' and int(np.argmax(p_worst)) == 1
    assert f'{worst.max():.2f}' == f'{here:.2f}' == f'{carried:.2f}'
    assert int(np.argmax(worst)) + 1 == joint == carrier
    # each amplitude is 0.286 / (D^-1)_ii rounded to the digits the file prints it with
    for a, want in zip(plant['disturbance.amplitude'], amp / np.diag(Minv)):
        half = 0.5 * 10.0 ** decimal.Decimal(repr(a)).as_tuple().exponent
        assert abs(a - want) <= half * (1 + 1e-9), (a, want, half)
    assert np.allclose(ctl['tvsl.gamma'], A)  # law (5)'s switching gain sized for d(t) alone
