"""docs/results.md's prose figures (outside the generated sections), each read from the page and
held to the product (issue 27): a constant or scenario setting it states, or the value the
product computes, at the printed digits. Where the page states what a test does (its tolerance,
its sample counts), the figure is held to that test's literal, read from its source, and where
cheap the claim is also recomputed here in-process. Every entry fails if the page's figure or
the product's value changes alone. In-process, no ROS, a few seconds."""
from __future__ import annotations

import inspect
import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from tools import readme_tables
from tvsl_control.cli import reproduce
from tvsl_control.core.control import inertia_estimate, tvsl_discrete
from tvsl_control.core.control.delay import HoldLength
from tvsl_control.core.design import stability, torque, tvsl_lines
from tvsl_control.core.params.tables import build_law, build_plant, build_reference
from tvsl_control.core.sim import metrics
from tvsl_control.core.sim import timing_trace as tt
from tvsl_control.core.sim.loop import simulate
from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.studies import delay as study
from tvsl_control.studies import landscape, robustness

ROOT = Path(__file__).resolve().parents[1]
WORDS = ' '.join((ROOT / 'docs' / 'results.md').read_text().split())
NUM = r'([-+]?[0-9]+(?:\.[0-9]+)?(?:e[-+]?[0-9]+)?)'
FRAC = r'([0-9]+/[0-9]+)'
LIST = r'\[([^\]]*)\]'
WORD = r'(\w+)'
TERM = r'([0-9.]+ (?:sin|cos) [0-9.]*t)'


def _find(pattern: str, text: str = WORDS) -> tuple[str, ...]:
    """The groups of `pattern` (literal text with NUM, FRAC, LIST, WORD, TERM placeholders)."""
    rx = re.escape(pattern)
    for name, sub in (('NUM', NUM), ('FRAC', FRAC), ('LIST', LIST), ('WORD', WORD),
                      ('TERM', TERM)):
        rx = rx.replace(name, sub)
    m = re.search(rx, text)
    assert m, f'the page no longer says: {pattern}'
    return m.groups()


def _value(text: str) -> float:
    """'0.3', '1e-9', '3/5', 'pi', 'pi/3' as a number."""
    text = text.strip()
    if text.startswith('pi'):
        return math.pi / (float(text[3:]) if text.startswith('pi/') else 1.0)
    return float(Fraction(text)) if '/' in text else float(text)


def _at(x: float, printed: str) -> bool:
    """`x` prints as `printed` at its printed decimals."""
    dec = len(printed.split('.')[1]) if '.' in printed else 0
    return f'{x:.{dec}f}' == f'{float(printed):.{dec}f}'


def _bound_at(x: float, printed: str) -> bool:
    """'within `printed`' is `x` rounded up at the printed digits: x <= printed, and one unit
    of the last printed digit less would not hold (a looser or tighter bound fails)."""
    dec = len(printed.split('.')[1]) if '.' in printed else 0
    return x <= float(printed) and x > float(printed) - 10.0 ** -dec


def _items(text: str) -> list[float]:
    return [_value(x) for x in text.split(',')]


def _terms(text: str) -> list[tuple[float, str, float]]:
    """'0.3 cos 10t, 0.4 cos 5t' / '1.0 sin t': (amplitude, function, frequency) each."""
    out = []
    for item in text.split(','):
        m = re.fullmatch(r'\s*([0-9.]+) (sin|cos) ([0-9.]*)t\s*', item)
        assert m, item
        out.append((float(m[1]), m[2], float(m[3] or 1.0)))
    return out


def _wave(terms, t) -> np.ndarray:
    return np.array([[a * (np.sin if f == 'sin' else np.cos)(w * x) for a, f, w in terms]
                     for x in t])


def _test_literals(name: str, pattern: str) -> list[str]:
    """Every match of `pattern` (a regex with one group) in test/`name`'s source: what a test
    the page names holds."""
    found = re.findall(pattern, (ROOT / 'test' / name).read_text())
    assert found, (name, pattern)
    return found


def _edge(stable, inside: float, outside: float) -> float:
    """The edge of a stable set between `inside` (stable) and `outside`, by bisection."""
    assert stable(inside) and not stable(outside), (inside, outside)
    for _ in range(50):
        mid = 0.5 * (inside + outside)
        inside, outside = (mid, outside) if stable(mid) else (inside, mid)
    return inside


# ------------------------------------------------------------------------------- paper 000
def test_paper000_set_up_is_the_scenario():
    """':9-11: e(0) = [pi, pi/3] rad, v_max = 2 rad/s, a_max = 4 rad/s^2, c_f = [1, 2] 1/s,
    d(t) = [0.3 cos 10t, 0.4 cos 5t] N m, gamma = diag(0.3, 0.4) N m, T = 2 ms': the scenario
    `reproduce paper000` loads (config/paper000_tvsl.yaml)."""
    e0, v_max, a_max, c_f, dist, g1, g2, T = _find(
        'Planar 2-DOF arm (eq. 24), e(0) = LIST rad, v_max = NUM rad/s, a_max = NUM rad/s^2, '
        'c_f = LIST 1/s, d(t) = LIST N m, gamma = diag(NUM, NUM) N m, T = NUM ms '
        '(`python -m tvsl_control.cli.reproduce paper000`)')
    sc = load_scenario('paper000')
    p, c = sc.plant, sc.controller
    np.testing.assert_allclose(np.subtract(p['initial_positions'], c['target_positions']),
                               _items(e0), rtol=0, atol=1e-12)
    assert c['tvsl.v_max'] == [float(v_max)] * 2 and c['tvsl.a_max'] == [float(a_max)] * 2
    assert c['tvsl.c_f'] == _items(c_f)
    assert c['tvsl.gamma'] == [float(g1), float(g2)]
    assert p['sample_time'] == c['sample_time'] == float(T) * 1e-3
    t = np.linspace(0.0, 2.0, 41)
    d = build_plant(p).disturbance
    np.testing.assert_allclose([d(x) for x in t], _wave(_terms(dist), t), rtol=0, atol=1e-12)


def test_paper000_design_gives_the_papers_A_and_t_f():
    """':24: A = [1.1072, 3.8197] 1/s^2 and t_f = [0.9032, 0.5236] s (joint 1: case v3 of eq.
    22, joint 2: the acceleration case of eq. 21)' and ':26: the table's 6 s horizon': the
    design of the scenario's example at the printed digits, its branches, reproduce.HORIZON."""
    A1, A2, t1, t2, case = _find(
        "The design gives the paper's A = [NUM, NUM] 1/s^2 and t_f = [NUM, NUM] s (joint 1: "
        "case WORD of eq. 22, joint 2: the acceleration case of eq. 21)")
    sc = load_scenario('paper000')
    c = sc.controller
    e0 = np.subtract(sc.plant['initial_positions'], c['target_positions'])
    lines = tvsl_lines.design_lines(e0, c['tvsl.v_max'], c['tvsl.a_max'], c['tvsl.c_f'])
    assert _at(lines[0].A, A1) and _at(lines[1].A, A2), [d.A for d in lines]
    assert _at(lines[0].t_f, t1) and _at(lines[1].t_f, t2), [d.t_f for d in lines]
    assert (lines[0].branch, lines[1].branch) == (case, 'a')
    (horizon,) = _find("`J eq.12` is eq. (12) over the table's NUM s horizon")
    assert float(horizon) == reproduce.HORIZON


# ------------------------------------------------------------------------------- paper 001
def test_paper001_section5_set_up_is_the_scenarios():
    """':51-54: d = 0.2 sin 3t (50), D^ = 0.95 D, C^ = 0.8 C, G^ = 0.9 G, F^ = 0.95 F, h = 2,
    lambda = 3, delta_A = diag(5, 6, 5), ..., p = 3/5; q_d = [1.0 sin t, 1.0 sin t, 0.2 sin t]
    from q(0) = [0.3, -0.3, 0.1]': both section-5 scenarios (p: DTSMC's), and D^, C^, G^ are
    readme_tables.MODEL_ERRORS (what the generated findings run paper 000 under)."""
    dist, D, C, G, F, h, lam, a1, a2, a3, p, ref, q0 = _find(
        'SCARA (eq. 48, consistent form), friction (49), d = TERM (50), D^ = NUM D, C^ = NUM C, '
        'G^ = NUM G, F^ = NUM F, h = NUM, lambda = NUM, delta_A = diag(NUM, NUM, NUM), '
        'delta_D of (51), p = FRAC; references q_d = LIST (rad, rad, m) from q(0) = LIST')
    scale = {'model_scale.inertia': float(D), 'model_scale.coriolis': float(C),
             'model_scale.gravity': float(G)}
    assert readme_tables.MODEL_ERRORS == scale
    t = np.linspace(0.0, 3.0, 31)
    for name in ('paper001_dlsmc', 'paper001_dtsmc'):
        sc = load_scenario(name)
        c = sc.controller
        assert {k: c[k] for k in scale} == scale, name
        assert c['model_scale.friction'] == float(F), name
        assert c['dsmc.h'] == [float(h)] * 3 and c['dsmc.lambda'] == [float(lam)] * 3, name
        assert c['dsmc.delta_a'] == [float(a1), float(a2), float(a3)], name
        assert sc.plant['initial_positions'] == _items(q0), name
        d = build_plant(sc.plant).disturbance
        np.testing.assert_allclose([d(x) for x in t], _wave(_terms(dist) * 3, t),
                                   rtol=0, atol=1e-12)
        r = build_reference(c, 3)
        np.testing.assert_allclose([r(x)[0] for x in t], _wave(_terms(ref), t),
                                   rtol=0, atol=1e-12)
    assert load_scenario('paper001_dtsmc').controller['dsmc.p'] == _value(p)


# ------------------------------------------------------------------------- closed forms, studies
def test_pinocchio_closed_forms_tolerance():
    """':90: the tests hold Pinocchio's D, C, G against these closed forms to 1e-9': test_model's
    TOL, and the SCARA's D, C, G within it here."""
    import test_model
    from tvsl_control.core.dynamics import closed_form as cf
    from tvsl_control.core.dynamics.load import load_model
    (tol,) = _find("is that arm; the tests hold Pinocchio's D, C, G against these closed forms "
                   "to NUM.")
    assert test_model.TOL == float(tol)
    model, arm = load_model('scara_3dof'), cf.closed_form_arm('scara_3dof')
    data = model.create_data()
    q, dq, _ = test_model._states(3, 12, count=20, prismatic_last=True)
    D, C, G = arm.inertia(q), arm.coriolis(q, dq), arm.gravity(q)
    for k in range(len(q)):
        assert np.max(np.abs(model.inertia(q[k], data) - D[k])) < float(tol)
        assert np.max(np.abs(model.coriolis(q[k], dq[k], data) - C[k])) < float(tol)
        assert np.max(np.abs(model.gravity(q[k], data) - G[k])) < float(tol)


def test_landscape_multiples_the_suite_reruns():
    """':121: `test_studies` reruns 0.1, 1 and 10 A_opt': landscape.multiples of the sample
    count test_studies runs the study with."""
    printed = _find('`test_studies` reruns NUM, NUM and NUM A_opt')
    (n,) = _test_literals('test_studies.py', r'landscape\.run\(samples=(\d+)')
    assert landscape.multiples(int(n)).tolist() == [float(x) for x in printed]


def test_robustness_bullet():
    """':125-131: Its 120 runs ... reruns 3 of the draws (... within 1 % of eq. (12)) ...
    within 1 % of eq. (12) at D^/D = 1.2 with the study's other errors ... (from 1.143; the
    fixed-gain loop's region reaches D^/D = 2.06 ...) gamma = [0.3, 0.4] N m, below d_max on
    purpose in the draws with u_4 > 1/3': the study's grid, test_studies' counts and
    tolerances, the run at D^/D = 1.2 in-process, the deadbeat law's and AUTO_GAINS[0]'s
    stability edges (stability.py), the scenario's gamma against the drawn amplitudes."""
    runs, drawn, pct = _find('Its NUM runs take too long for the suite, which reruns NUM of the '
                             'draws (`test_studies`: DLSMC does not diverge, the discrete TVSL '
                             'stays within NUM % of eq. (12))')
    pct2, top, onset, fixed_hi, g1, g2, u4 = _find(
        'the discrete TVSL with its defaults stays within NUM % of eq. (12) at D^/D = NUM with '
        "the study's other errors (`test_studies`), where the deadbeat gains of earlier versions "
        "diverged (from NUM; the fixed-gain loop's region reaches D^/D = NUM: `test_delay.py`). "
        'Law (5) keeps gamma = [NUM, NUM] N m, below d_max on purpose in the draws with '
        'u_4 > FRAC.')
    assert int(runs) == robustness.DEFAULT_SAMPLES * len(robustness.LAWS)
    assert _test_literals('test_studies.py', r'robustness\.run\(samples=(\d+)') == [drawn]
    # the tolerances of test_studies' two robustness tests: the 3 draws, then D^/D = 1.2
    assert _test_literals('test_studies.py',
                          r"r\['itae_ratio'\] == pytest\.approx\(1\.0, abs=([0-9.]+)\)") \
        == [str(float(pct) / 100)]
    assert set(_test_literals('test_studies.py',
                              r"np\.allclose\(\w+\['itae_ratio'\], 1\.0, atol=([0-9.]+)\)")) \
        == {str(float(pct2) / 100)}
    u = [1.0, 0.25, 0.25, 0.375, 1 / 3, 0.0, 0.0]   # the top of the D^ draw, paper-like others
    assert robustness.overrides('paper000', u)[2]['inertia'] == pytest.approx(float(top), rel=1e-12)
    r = robustness.run_one('tvsl_discrete', u)
    assert r['finite'] and np.all(np.abs(r['itae_ratio'] - 1) < float(pct2) / 100), r
    deadbeat = lambda k: stability.spectral_radius(0, k, 0.0, 1.0, 2, 1.0) < 1.0  # noqa: E731
    assert _at(_edge(deadbeat, 1.0, 1.3), onset)
    fixed = lambda k: stability.spectral_radius(  # noqa: E731
        0, k, *tvsl_discrete.AUTO_GAINS[0]) < 1.0
    assert _at(_edge(fixed, 1.0, 10.0), fixed_hi)
    sc = load_scenario('paper000')
    assert sc.controller['tvsl.gamma'] == [float(g1), float(g2)]
    # d_max = 3 u_4 x the amplitude: gamma < d_max exactly where u_4 > gamma / (3 x amplitude)
    full = robustness.overrides('paper000', [0.5] * 4 + [1.0, 0.0, 0.0])[0]
    np.testing.assert_allclose(np.divide(sc.controller['tvsl.gamma'],
                                         full['disturbance.amplitude']),
                               _value(u4), rtol=1e-12)


def test_the_deadbeat_laws_closed_forms():
    """':155: Jury: D^/D < 4/3 for the deadbeat law with a one-sample observer; onset 1.143
    with the one-step extrapolation' (and ':44-45: its onset 1.143'): the edges of
    stability.py's loop, 4/3 to 1e-9, the onset at the printed digits."""
    jury, onset = _find('(Jury: D^/D < FRAC for the deadbeat law with a one-sample observer; '
                        'onset NUM with the one-step extrapolation')
    (onset2,) = _find('[0.5, 1.14], its onset NUM the nonlinear loop shows too')
    one = lambda k: stability.spectral_radius(0, k, 0.0, 1.0, 1) < 1.0  # noqa: E731
    assert _edge(one, 1.0, 2.0) == pytest.approx(_value(jury), abs=1e-9)
    two = lambda k: stability.spectral_radius(0, k, 0.0, 1.0, 2, 1.0) < 1.0  # noqa: E731
    edge = _edge(two, 1.0, 1.3)
    assert _at(edge, onset) and _at(edge, onset2), edge


# --------------------------------------------------------------------- command delay, envelope
def test_envelope_set_up_and_grids_are_the_study():
    """':172-174: T = 2 ms, 6 s ... from 30 ms after the start', ':208-209: d = 0, 1 and 2, D^/D
    from 0.5 to 2, ... on 10 % of the steps', ':215: d = 0..3 and D^/D = 0.4..2.5', ':270:
    Paper 000's example, 6 s': studies/delay.py's constants and paper 000's scenario."""
    T, horizon, settle = _find("Paper 000's example at T = NUM ms, NUM s, with d(t), plant delay = "
                               "declared delay, the controller's defaults (the inertia estimate "
                               'on), peaks and rises from NUM ms after the start')
    assert load_scenario('paper000').plant['sample_time'] == float(T) * 1e-3
    assert study.DURATION['paper000'] == float(horizon)
    assert study.SETTLE == pytest.approx(float(settle) * 1e-3, rel=1e-12)
    d0, d1, d2, k_lo, k_hi, share = _find(
        'Every target is met at d = NUM, NUM and NUM, D^/D from NUM to NUM, and with the real '
        'delay one period longer or shorter than declared on NUM % of the steps')
    assert study.TARGET_DELAYS == (int(d0), int(d1), int(d2))
    assert (min(study.TARGET_KAPPAS), max(study.TARGET_KAPPAS)) == (float(k_lo), float(k_hi))
    assert study.JITTER == pytest.approx(float(share) / 100, rel=1e-12)
    lo, hi, kl, kh = _find('`tvsl_study delay` maps every law over d = NUM..NUM and '
                           'D^/D = NUM..NUM (heat maps, CSV, JSON)')
    assert (study.DELAYS[0], study.DELAYS[-1]) == (int(lo), int(hi))
    assert study.DELAYS == tuple(range(int(lo), int(hi) + 1))
    assert (min(study.KAPPAS), max(study.KAPPAS)) == (float(kl), float(kh))
    (timing_horizon,) = _find("Paper 000's example, NUM s, d(t), D^ = D, the defaults; per joint")
    assert study.DURATION['paper000'] == float(timing_horizon)


def test_host_sensitive_margin_of_the_section5_table():
    """':230: DTSMC's rows of the section-5 table within 15 %': readme_tables.HOST_SENSITIVE."""
    (pct,) = _find("test_readme holds this table within 10 % (`readme_tables.HOST_SENSITIVE`), "
                   "DTSMC's rows of the section-5 table within NUM %")
    assert readme_tables.HOST_SENSITIVE['reproduce-paper001'] == float(pct) / 100


def test_through_the_nodes_paragraph():
    """':234-243: T = 2 ms, `command_delay` 1, 'to 1e-9 rad', 'within 2 % of eq. (12)', 'twice
    the arm's', '2 % target ... (lockstep, in-process)', 'within 50 %': test_delay_nodes'
    literals (its runs need DDS), and the in-process delayed loop of each of its three
    controllers recomputed here within the printed 2 %, as that test judges it."""
    T, d, err, pct, times = _find(
        "Through the nodes (`test/test_delay_nodes.py`, paper 000's example, T = NUM ms): in "
        'lockstep with `command_delay` NUM on both nodes the recorded states are the in-process '
        "delayed loop's to NUM rad and the ITAE is within NUM % of eq. (12); the same holds on a "
        "controller whose inertia is WORD the arm's")
    pct2, loose = _find('the NUM % target is held through the same schedule deterministically '
                        "(lockstep, in-process), and the real-time runs are bounded at what a "
                        "shared machine's scheduling cannot break (no divergence, within NUM %)")
    src = 'test_delay_nodes.py'
    assert load_scenario('paper000').plant['sample_time'] == float(T) * 1e-3
    assert set(_test_literals(src, r"'command_delay:=(\d+)'")) == {d}
    assert _test_literals(src, r'assert err < ([0-9.e-]+)') == [err]
    assert set(_test_literals(src, r'rtol=([0-9.]+)\)')) == {str(float(pct) / 100)}
    assert pct2 == pct
    assert set(_test_literals(src, r"'model_scale\.inertia': ([0-9.]+)")) == \
        {str(float({'twice': 2}[times]))}
    assert set(_test_literals(src, r'abs\(got / J - 1\.0\) < ([0-9.]+)\)')) == \
        {str(float(loose) / 100)}
    duration, delay, T = 3.0, int(d), float(T) * 1e-3
    for settings in ({}, {'model_scale.inertia': 2.0},
                     {'model_scale.inertia': 2.0, 'tvsl.inertia_estimate': False}):
        sc = load_scenario('paper000').with_overrides(
            plant={'command_delay': delay},
            controller={'law': 'tvsl_discrete', 'command_delay': delay, **settings})
        r = sc.simulate(duration=duration)
        q_d = np.array(sc.controller['target_positions'])
        lines = tvsl_lines.design_lines(r.q[0] - q_d, sc.controller['tvsl.v_max'],
                                        sc.controller['tvsl.a_max'], sc.controller['tvsl.c_f'])
        J = np.array([tvsl_lines.itae(x.A, x.e0, x.c_f, duration - T) for x in lines])
        got = metrics.evaluate(r.t[1:] - T, r.q[1:], r.dq[1:], q_d, np.zeros(2)).itae
        assert np.all(np.abs(got / J - 1) < float(pct) / 100), (settings, got / J)


# ------------------------------------------------------------------------------ timing faults
def test_loaded_host_traces():
    """':247-250: real time at 1 kHz with two busy loops ... on this 2-core machine
    (`command_timing: next_period`, the controller's `command_delay: 1`), ... 79.5-89.4 % in
    the three traces': the recorded traces' own metadata, the timing rows' delay, and their
    stale shares as the delay-timing table counts them (fit to the run's length)."""
    khz, loops, cores, d, lo, hi, three = _find(
        'In real time at NUM kHz with WORD busy loops (`python3 -c "while True: pass"`) beside '
        'arm_sim and smc_controller on this NUM-core machine (`command_timing: next_period`, '
        "the controller's `command_delay: NUM`), most steps held a stale command (NUM-NUM % in "
        'the WORD traces of the table below)')
    names = tt.recorded_traces()
    assert len(names) == {'three': 3}[three]
    traces = [tt.load_trace(n) for n in names]
    assert {x.sample_time for x in traces} == {1e-3 / float(khz)}
    n_loops = {'two': 2}[loops]
    assert all(f'{n_loops} busy loops' in x.name and 'next_period' in x.name for x in traces)
    said = [re.search(r'(\d+)-core host', x.name) for x in traces]
    assert any(said) and {m[1] for m in said if m} == {cores}
    recorded = [t for t in study.timing_tasks(fixed=False) if isinstance(t['trace'], str)]
    assert sorted(t['trace'] for t in recorded) == list(names)
    assert {t['delay'] for t in recorded} == {int(d)}
    shares = []
    for name, x in zip(names, traces):
        N = int(round(study.DURATION['paper000'] / x.sample_time)) + 1
        shares.append(100 * study.timing_of(name, N, x.sample_time).fit(N).stale_share())
    assert _at(min(shares), lo) and _at(max(shares), hi), shares


def test_hold_length_paragraphs():
    """':255-256: (s -> 0.5 s per period): ... overshoots for L > 4', ':263: forgotten at 0.9
    per period': the steering of AUTO_GAINS_ESTIMATE at d = 1 (the loaded-host runs' delay),
    2 / (1 - rho), and HoldLength's forgetting as the law builds it."""
    rho, L = _find('select (s -> NUM s per period): a command held L periods corrects L times, '
                   'overshoots for L > NUM,')
    rho_d1 = tvsl_discrete.AUTO_GAINS_ESTIMATE[1][0]
    assert rho_d1 == float(rho)
    assert 2.0 / (1.0 - rho_d1) == float(L)
    (forget,) = _find('keeps the longest hold of late, forgotten at NUM per period')
    assert inspect.signature(HoldLength).parameters['forget'].default == float(forget)
    sc = load_scenario('paper000')
    law = build_law({**sc.controller, 'law': 'tvsl_discrete'},
                    q_start=build_plant(sc.plant).q0)
    assert law.hold.forget == float(forget)


# ---------------------------------------------------------------------- the inertia estimate
def test_observer_reading_point_and_the_gain_search():
    """':376: the 20 ms windows' (metrics.ACCELERATION_WINDOW); ':380-387: d = 1 ... read 1
    step ahead ..., held over the step 2 steps ahead (d + 1) ... stable over D^/D in [0.5, 2]
    ... put D^/D = 2 above the wide band's 1.3 a_max': the fixed-gain AUTO_GAINS' horizon at
    d = 1, d + 1, and studies/delay.py's wide band."""
    (window,) = _find('(1.09-1.14 a_max, chattering through the NUM ms windows)')
    assert metrics.ACCELERATION_WINDOW == pytest.approx(float(window) * 1e-3, rel=1e-12)
    d, ahead, held = _find("Without the estimate, paper 000's d = NUM misses the rise of |e| "
                           'because the observer answers d(t) a period late: its line is read '
                           'NUM step ahead of its newest sample, while the command it corrects '
                           'is held over the step NUM steps ahead (d + 1)')
    assert tvsl_discrete.AUTO_GAINS[int(d)][3] == float(ahead)
    # the plant's schedule: the answer to state k (delay d) is first held over step k + d,
    # the step that ends d + 1 steps after the state it read
    from tvsl_control.core.sim.command_timing import CommandSchedule
    sched = CommandSchedule(0.002, int(d))
    sched.add(0, 0.0, np.zeros(2))
    first = next(k for k in range(10) if any(p.u is not None for p in sched.take(k)[0]))
    assert first + 1 == int(held)
    lo, hi, d2, k, acc = _find(
        'among gains stable over D^/D in [NUM, NUM] by `core/design/stability.py`, found no fixed '
        'set that meets both bands at d = NUM: the ones that meet the tight band put D^/D = NUM '
        "above the wide band's NUM a_max")
    assert study.WIDE['kappa'] == (float(lo), float(hi)) and float(k) == float(hi)
    assert int(d2) == int(d) and study.WIDE['acceleration'] == float(acc)


def test_inertia_estimate_paragraph():
    """':392-398: forgetting 0.98, below 1 % of D^ a, g moving by more than 2 % in a step, 'At
    D^/D = 2 and d = 1 g is within 0.004 % of 0.5 after 20 ms, and the fast gains' model-error
    loop closes at D^'/D = 1': inertia_estimate.py's constants, tvsl_discrete.RESCALE_STEP, and
    paper 000's closed loop (the defaults, T = 2 ms) run here to 30 ms."""
    (lam,) = _find('by least squares (forgetting NUM)')
    assert inertia_estimate.FORGETTING == float(lam)
    (quiet,) = _find('A step whose acceleration barely changes (below NUM % of D^ a)')
    assert math.sqrt(inertia_estimate.QUIET_STEP) == pytest.approx(float(quiet) / 100, rel=1e-12)
    (moves,) = _find('when g moves by more than NUM % in a step the observer forgets')
    assert tvsl_discrete.RESCALE_STEP == pytest.approx(float(moves) / 100, rel=1e-12)
    kappa, d, pct, g_want, ms, closes = _find(
        "At D^/D = NUM and d = NUM g is within NUM % of NUM after NUM ms, and the fast gains' "
        "model-error loop closes at D^'/D = NUM.")
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    T = setup.sample_time
    law = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': int(d),
                     'model_scale.inertia': float(kappa)}, q_start=setup.q0)
    seen, step = {}, law.step

    def spy(t, q, dq, applied=None):
        out = step(t, q, dq, applied)
        seen[round(t / T)] = law.inertia.g
        return out
    law.step = spy
    simulate(setup.model, law, sample_time=T, duration=float(ms) * 1e-3 + 5 * T, q0=setup.q0,
             dq0=setup.dq0, disturbance=setup.disturbance, command_delay=int(d))
    assert _at(1.0 / float(kappa), g_want)
    g = seen[round(float(ms) * 1e-3 / T)]
    assert _bound_at(100 * abs(g / _value(g_want) - 1.0), pct), g
    assert _at(g * float(kappa), closes), g


# --------------------------------------------------------------------------- torque design
def test_peak_torque_sampling():
    """':470-472: at 1/32 of the shortest time scale ..., at most 0.01 rad of joint travel per
    sample ... Tests hold it against 20001 samples': core/design/torque.py's grid constants and
    test_torque_design's dense sampling."""
    step, angle, dense = _find('and between them at FRAC of the shortest time scale (1/sqrt(A), '
                               '1/c_f) and at most NUM rad of joint travel per sample; every '
                               'sampled local maximum is refined (bounded Brent). Tests hold it '
                               'against NUM samples')
    assert Fraction(step) == Fraction(1, torque.STEPS_PER_TIME_SCALE)
    assert torque.ANGLE_STEP == float(angle)
    assert _test_literals('test_torque_design.py',
                          r'np\.linspace\(0\.0, t_end, (\d+)\)') == [dense]
