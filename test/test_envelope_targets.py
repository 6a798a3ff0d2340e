"""The command-delay envelope's targets as the README words them (issue 27, finding 1).

The targets are written once, in the README's paragraph before the delay-targets table; this
file reads that paragraph's literals and holds (a) the product's constants (studies/delay.py
``TIGHT``, ``WIDE``, ``JITTERED``, ``JITTER``) to them, (b) the envelope's runs (the very runs
readme_tables prints, cached) to them and to the prose's tighter summary of those runs, and
(c) every verdict the three envelope tables print to the README's targets applied to the
numbers printed beside it. A changed target, in the README or in the product, fails here.
"""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from tools import readme_tables
from tvsl_control.studies import delay as study

README = Path(__file__).resolve().parents[1] / 'README.md'
NUM = r'([0-9]+(?:\.[0-9]+)?(?:e-?[0-9]+)?)'


def _flat(text: str) -> str:
    return ' '.join(text.split())


def _find(pattern: str, text: str):
    """`pattern` with NUM for each number (a literal otherwise); the numbers as floats."""
    rx = re.escape(pattern).replace(re.escape('NUM'), NUM)
    m = re.search(rx, text)
    assert m, f'the README no longer says: {pattern}'
    return [float(x) for x in m.groups()]


def readme_targets() -> dict:
    """{'tight', 'wide', 'jitter'}: the targets as the README prints them, in the product's
    form (relative ITAE, ratios to v_max / a_max, rise [rad]); 'share': the jitter's share."""
    text = _flat(readme_tables.docs_text())
    (t_lo, t_hi, t_itae, t_vel, t_acc, t_rise, w_lo, w_hi, w_itae, w_acc, j_share,
     j_itae) = _find(
        'Targets: for D^/D in [NUM, NUM] (tight) ITAE within NUM % of eq. (12), '
        '|de| <= NUM v_max, |dde| <= NUM a_max, |e| never rising by more than NUM rad; '
        'for D^/D in [NUM, NUM] (wide) no divergence, ITAE within NUM %, |dde| <= NUM a_max; '
        'with the real delay one period off on NUM % of the steps (jitter) no divergence, '
        'ITAE within NUM %, the peaks not bounded.', text)
    return {'tight': {'kappa': (t_lo, t_hi), 'itae': t_itae / 100, 'velocity': t_vel,
                      'acceleration': t_acc, 'rise': t_rise},
            'wide': {'kappa': (w_lo, w_hi), 'itae': w_itae / 100, 'acceleration': w_acc},
            'jitter': {'itae': j_itae / 100, 'acceleration': math.inf},
            'share': j_share / 100}


def band(targets: dict, kappa: float, jitter: bool) -> str | None:
    """The README's band of a run: 'jitter', 'tight' or 'wide' (None: no target there)."""
    if jitter:
        return 'jitter'
    for name in ('tight', 'wide'):
        lo, hi = targets[name]['kappa']
        if lo <= kappa <= hi:
            return name
    return None


def judge(targets: dict, name: str, diverged: bool, itae_pct, vel, acc, rise,
          printed: bool = False) -> bool | None:
    """The README's words applied to a run's figures (ITAE excess [%], ratios, rise [rad]).
    `printed`: the figures are the table's rounded ones, so a figure that prints as its limit
    decides nothing (None unless another figure decides)."""
    if diverged:
        return False
    t = targets[name]
    checks = [(np.abs(itae_pct), 100 * t['itae']), (acc, t['acceleration'])]
    if 'velocity' in t:
        checks.append((vel, t['velocity']))
    if 'rise' in t:
        checks.append((rise, t['rise']))
    undecided = False
    for values, limit in checks:
        values = np.atleast_1d(np.asarray(values, dtype=float))
        if np.any(values > limit):
            return False
        undecided = undecided or (printed and np.any(np.isclose(values, limit, rtol=1e-12)))
    return None if undecided else True


def test_the_products_targets_are_the_readmes_words():
    """studies/delay.py's constants, which readme_tables prints the verdicts with, are the
    README's targets."""
    t = readme_targets()
    for ours, theirs in ((study.TIGHT, t['tight']), (study.WIDE, t['wide']),
                         (study.JITTERED, t['jitter'])):
        assert ours.keys() == theirs.keys()
        for k, v in theirs.items():
            assert ours[k] == pytest.approx(v, rel=1e-12), (k, ours[k], v)
    assert study.JITTER == pytest.approx(t['share'], rel=1e-12)
    # the jitter rows run each D^/D of the tight band
    assert study.JITTER_KAPPAS == t['tight']['kappa']


@pytest.fixture(scope='module')
def envelope_runs():
    """The discrete TVSL's envelope on paper 000: the runs of the README's delay-targets table
    (readme_tables' cache, shared with test_readme and test_delay in one pytest process)."""
    return readme_tables.delay_targets_runs()


def _figures(r):
    return (r['diverged'], 100 * (np.asarray(r['itae_ratio']) - 1), r['velocity_ratio'],
            r['acceleration_ratio'], r['largest_rise'])


def test_the_envelope_runs_meet_the_readmes_targets(envelope_runs):
    """Every target met at d = 0, 1 and 2, D^/D from 0.5 to 2, and jittering (the README's
    'Every target is met ...'), judged by the README's numbers; and the prose's summary of
    those runs ('ITAE within 0.8 % of eq. (12), |dde| within 1 % of a_max, |e| rising by at
    most 9e-5 rad, 1.3e-4 in the jitter rows') held at its printed digits."""
    t = readme_targets()
    assert {r['delay'] for r in envelope_runs} == {0, 1, 2}
    assert {r['kappa'] for r in envelope_runs} == {0.5, 0.8, 1.0, 1.25, 2.0}
    for r in envelope_runs:
        name = band(t, r['kappa'], bool(r['jitter']))
        assert name is not None, r['kappa']
        assert judge(t, name, *_figures(r)), (name, r['delay'], r['kappa'], r['jitter'])
    itae, acc, rise, rise_jitter = _find(
        'seeded): ITAE within NUM % of eq. (12), |dde| at most NUM a_max, |e| rising by at '
        'most NUM rad, NUM in the jitter rows', _flat(readme_tables.docs_text()))
    worst_itae = max(float(np.max(np.abs(_figures(r)[1]))) for r in envelope_runs)
    worst_acc = max(float(np.max(r['acceleration_ratio'])) for r in envelope_runs)
    steady = [r for r in envelope_runs if not r['jitter']]
    jittered = [r for r in envelope_runs if r['jitter']]
    worst_rise = max(float(np.max(r['largest_rise'])) for r in steady)
    worst_rise_jitter = max(float(np.max(r['largest_rise'])) for r in jittered)
    print(f'worst: ITAE {worst_itae:.3f} %, |dde| {worst_acc:.4f} a_max, rise {worst_rise:.3g}, '
          f'{worst_rise_jitter:.3g} jittered')
    # the worst of the runs, at the printed digits (a looser or tighter figure fails)
    assert f'{worst_itae:.1f}' == f'{itae:.1f}', worst_itae
    assert f'{worst_acc:.3f}' == f'{acc:.3f}', worst_acc
    assert f'{worst_rise:.0e}' == f'{rise:.0e}', worst_rise
    assert f'{worst_rise_jitter:.1e}' == f'{rise_jitter:.1e}', worst_rise_jitter


def _rows(section: str):
    """(d cell, D^/D, ITAE cell, velocity cell, acceleration cell, rise cell, verdict) of each
    row of a generated envelope table in the README."""
    body = readme_tables.section(readme_tables.docs_text(), section)
    assert body is not None, section
    rows = []
    for line in body.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        assert len(cells) == 7, line
        rows.append(cells)
    return rows


def _numbers(cell: str) -> list[float]:
    """'a / b' per joint or 'x (j)' of the worst joint: the figures (not the joint number)."""
    return [float(x) for x in re.findall(r'[-+]?[0-9.]+(?:e[-+]?[0-9]+)?',
                                         re.sub(r'\(\d+\)', '', cell))]


@pytest.mark.parametrize('section', ['delay-targets', 'delay-targets-fixed',
                                     'delay-targets-urdf'])
def test_every_printed_verdict_is_the_readmes_targets_on_its_row(section):
    """Each row's 'tight: met' / 'wide: MISSED' / 'jitter: met' is what the README's targets
    say of the figures printed beside it (a figure printed as its limit decides nothing)."""
    t = readme_targets()
    rows = _rows(section)
    assert len(rows) >= 15
    for d, kappa, itae, vel, acc, rise, verdict in rows:
        name = band(t, float(kappa), 'on ' in d and '% of the steps' in d)
        said, result = verdict.split(': ')
        assert said == name, (section, d, kappa, verdict)
        if itae == 'diverged':
            assert result == 'MISSED', (section, d, kappa)
            continue
        ok = judge(t, name, False, _numbers(itae), _numbers(vel), _numbers(acc),
                   _numbers(rise), printed=True)
        if ok is not None:
            assert result == ('met' if ok else 'MISSED'), (section, d, kappa, verdict)


def test_the_fixed_gain_loop_rejects_d_more_slowly_at_a_longer_period():
    """README (the fixed-gain loop's gains are per step): 'in-process, d = 1, D^/D = 1: joint
    2's ITAE +0.90 % at 2 ms, +3.9 % at 4 ms, +36 % at 10 ms', each at its printed digits:
    studies.delay.run_one of that loop (FIXED_GAINS: no inertia estimate, AUTO_GAINS for d = 1)
    on paper 000 with the plant's and the controller's period set to T."""
    words = _flat(readme_tables.docs_text())
    rx = (r"in-process, d = 1, D\^/D = 1: joint 2's ITAE \+([0-9.]+) % at 2 ms, \+([0-9.]+) % "
          r"at 4 ms, \+([0-9.]+) % at 10 ms")
    m = re.search(rx, words)
    assert m, 'the README no longer says it'
    base = study.scenario
    for T, printed in zip((0.002, 0.004, 0.010), m.groups()):
        study.scenario = lambda name, plant=None, T=T: base(name, plant=plant).with_overrides(
            plant={'sample_time': T}, controller={'sample_time': T})
        try:
            r = study.run_one('tvsl_discrete', 1, 1.0, gains='fixed')
        finally:
            study.scenario = base
        assert not r['diverged'], T
        got = 100 * (r['itae_ratio'][1] - 1)
        decimals = len(printed.split('.')[1]) if '.' in printed else 0
        print(f'T = {T * 1e3:g} ms: joint 2 ITAE {got:+.4f} % (README +{printed} %)')
        assert f'{got:.{decimals}f}' == printed, (T, got, printed)


def test_where_the_envelope_stops_working_at_d_3():
    """README: 'at d = 3 (beyond the envelope asked for; measured, not a table) nothing diverges
    for D^/D 0.4-2.5 and the ITAE stays within 1.3 %, but on paper 000 |e| rises by 1.3e-4 rad
    (tight band: 1e-4) and D^/D = 2.5 reaches 1.19 a_max', at its printed digits, on all nine
    D^/D of the study's grid (studies.delay.KAPPAS; measured: ITAE +1.28 %, rise 1.29e-4 rad,
    1.190 a_max, none diverged). The xArm7 clause of that sentence: test_xarm7_envelope."""
    from tvsl_control.studies.runner import run_many
    words = _flat(readme_tables.docs_text())
    lo, hi, itae, rise, band, kappa, acc = _find(
        'at d = 3 (beyond the envelope asked for; measured, not a table) nothing diverges for '
        'D^/D NUM-NUM and the ITAE stays within NUM %, but on paper 000 |e| rises by NUM rad '
        '(tight band: NUM) and D^/D = NUM reaches NUM a_max', words)
    assert band == study.TIGHT['rise'] and rise > band  # the rise this sentence says is beyond
    assert (min(study.KAPPAS), max(study.KAPPAS)) == (lo, hi) and kappa == hi
    rows = run_many(study.run_one, [dict(law='tvsl_discrete', delay=3, kappa=float(k))
                                    for k in study.KAPPAS], workers=2)
    assert not any(r['diverged'] for r in rows)
    worst_itae = max(float(np.max(np.abs(r['itae_ratio'] - 1))) * 100 for r in rows)
    worst_rise = max(float(np.max(r['largest_rise'])) for r in rows)
    (last,) = [r for r in rows if r['kappa'] == kappa]
    print(f'd = 3: ITAE {worst_itae:.3f} %, rise {worst_rise:.3g} rad, '
          f'{np.max(last["acceleration_ratio"]):.4f} a_max at D^/D = {kappa:g}')
    assert f'{worst_itae:.1f}' == f'{itae:.1f}', worst_itae
    assert f'{worst_rise:.1e}' == f'{rise:.1e}' and worst_rise > 1e-4  # misses the tight band
    assert f'{np.max(last["acceleration_ratio"]):.2f}' == f'{acc:.2f}'
