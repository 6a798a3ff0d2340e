"""Commands that take effect late (issue: the loop as a real robot closes it).

The delayed plant against an explicit reference, the prediction against the plant it predicts,
the derived stability region against the nonlinear closed loop, and the discrete TVSL's targets
on paper 000's example (the README's delay table).
"""
import math
import re

import numpy as np
import pytest

from tvsl_control.core.sim import integrate
from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.control.delay import DelayCompensated, InFlight, Predictor
from tvsl_control.core.control.law import control_output
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.dynamics.model import ModelScale
from tvsl_control.core.params.tables import ParameterError, build_law, build_plant
from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.core.sim.metrics import ACCELERATION_WINDOW, windowed_acceleration
from tvsl_control.core.sim.loop import simulate
from tvsl_control.core.design.stability import spectral_radius, stable_range
from tools import readme_tables
from tvsl_control.core.control.tvsl import TvslLaw
from tvsl_control.core.control.tvsl_discrete import AUTO_GAINS_ESTIMATE, DiscreteTvslLaw, auto_gains
from tvsl_control.studies import delay as study

T = 2e-3


class _Scripted:
    """A 'law' answering state k with a torque that depends only on k: what the plant does with
    the answers is then checkable against a loop written out by hand."""

    def __init__(self, n):
        self.n = n
        self.seen = []

    def start(self, t0, q, dq):
        pass

    def step(self, t, q, dq, applied=None):
        k = int(round(t / T))
        self.seen.append(None if applied is None else np.array(applied))
        u = np.array([0.5 * math.sin(0.01 * k + i) + 0.1 * i for i in range(self.n)])
        z = np.zeros(self.n)
        return control_output(u, z, z, z, z, z, np.zeros(self.n, dtype=bool))


def _answer(k, n):
    return np.array([0.5 * math.sin(0.01 * k + i) + 0.1 * i for i in range(n)])


@pytest.mark.parametrize('d', [0, 1, 2, 5])
def test_delayed_plant_holds_answer_k_over_step_k_plus_d(d):
    arm = load_model('planar_2dof')
    data = arm.create_data()
    N = 60
    law = _Scripted(2)
    r = simulate(arm, law, sample_time=T, duration=(N - 1) * T, q0=[0.3, -0.2],
                 command_delay=d, substeps=2)
    q, dq = np.array([0.3, -0.2]), np.zeros(2)
    for k in range(N - 1):
        np.testing.assert_array_equal(r.q[k], q)
        if k < d:  # nothing of the controller's held yet: the brakes hold the arm
            np.testing.assert_array_equal(r.u[k], 0.0)
            continue
        u = _answer(k - d, 2)
        np.testing.assert_array_equal(r.u[k], u)
        q, dq = integrate.step(arm, data, q, dq, u, k * T, T, None, 2)
    np.testing.assert_array_equal(r.q[N - 1], q)
    # the controller is told what was held over the step that ended at each state
    for k in range(1, N):
        np.testing.assert_array_equal(law.seen[k], r.u[k - 1])


def test_late_and_early_answers_follow_arm_sims_schedule():
    """Per-answer delays: answer j takes effect at step j + d_j, as arm_sim schedules it: an
    answer that would take effect before an older one still in flight takes its place (the
    newest wins), and a step with nothing new holds the last answer."""
    arm = load_model('planar_2dof')
    delays = np.array([1, 3, 1, 1, 2, 0, 1, 1, 1, 1])
    law = _Scripted(2)
    r = simulate(arm, law, sample_time=T, duration=9 * T, q0=[0.0, 0.0], command_delay=delays)
    pending, held, expected = [], None, []
    for k in range(10):
        m = k + delays[k]
        if pending and m <= pending[-1][0]:
            pending[-1] = (pending[-1][0], k)
        else:
            pending.append((m, k))
        while pending and pending[0][0] <= k:
            held = pending.pop(0)[1]
        expected.append(held)
    for k, j in enumerate(expected):
        np.testing.assert_array_equal(r.u[k], 0.0 if j is None else _answer(j, 2))
    # answers 2 and 3 (due at 3 and 4) each take the place of the one in flight due at 4, so
    # answer 3 acts from step 4; answer 5 (due at 5) takes the place of answer 4 (due at 6)
    assert expected == [None, 0, 0, 0, 3, 3, 5, 6, 7, 8]


def test_in_flight_keeps_the_last_d_commands():
    f = InFlight(2)
    assert f.commands() == (None, None)
    f.sent(1)
    f.sent(2)
    f.sent(3)
    assert f.commands() == (2, 3)
    f.clear()
    assert f.commands() == (None, None)
    assert InFlight(0).commands() == ()
    with pytest.raises(ValueError, match='whole number of periods >= 0'):
        InFlight(-1)


def test_prediction_is_exact_on_the_nominal_model_without_disturbance():
    """The predictor is the plant's RK4 on the nominal model: with the same sub-steps and the
    true model as the nominal one (no friction, no d(t)) it lands where the plant does, to the
    rounding of solve(D, .) against Pinocchio's ABA (1e-12 over a few periods)."""
    arm = load_model('planar_2dof')
    data = arm.create_data()
    rng = np.random.default_rng(4)
    pred = Predictor(arm, arm.create_data(), T, substeps=4)
    for _ in range(20):
        q, dq = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)
        cmds = [rng.uniform(-5, 5, 2) for _ in range(3)]
        qp, dqp = pred.predict(q, dq, cmds)
        for k, u in enumerate(cmds):
            q, dq = integrate.step(arm, data, q, dq, u, k * T, T, None, 4)
        np.testing.assert_allclose(qp, q, atol=1e-12)
        np.testing.assert_allclose(dqp, dq, atol=1e-12)
    # a slot with nothing held (braked) leaves the state where it is
    q0 = np.array([0.1, 0.2])
    qb, dqb = pred.predict(q0, np.zeros(2), [None])
    np.testing.assert_array_equal(qb, q0)


@pytest.mark.parametrize('law_name', ['tvsl', 'tvsl_discrete'])
def test_delayed_loop_on_the_nominal_model_is_the_ideal_loop_shifted(law_name):
    """Exact model, no disturbance: with the prediction a loop whose commands arrive d = 2
    periods late is the ideal loop (d = 0) shifted by d T. The lines start where the first
    command takes effect, the law answers the predicted state (which is the true one, to the
    predictor's rounding: it integrates with the plant's 4 sub-steps here), so the arm follows
    the same path 4 ms later."""
    sc = load_scenario('paper000')
    setup = build_plant({**sc.plant, 'disturbance.amplitude': [0.0, 0.0]})
    d = 2
    runs = {}
    # the same gains at both delays (left to the law they are chosen per delay)
    gains = {'tvsl.steer_rate': 150.0, 'tvsl.observer_bandwidth': 150.0,
             'tvsl.observer_window': 3}
    for delay in (0, d):
        if law_name == 'tvsl_discrete':
            law = DiscreteTvslLaw(setup.model, sc.controller['target_positions'], v_max=2,
                                  a_max=4, c_f=[1, 2], sample_time=T, command_delay=delay,
                                  steer_rate=150.0, observer_bandwidth=150.0, observer_window=3,
                                  observer_horizon=1.0)
        else:
            law = build_law({**sc.controller, **gains, 'law': law_name,
                             'command_delay': delay}, q_start=setup.q0)
        if delay:
            if law_name == 'tvsl':
                law._predictor.substeps = 4
        runs[delay] = simulate(setup.model, law, sample_time=T, duration=1.0, q0=setup.q0,
                               substeps=4, command_delay=delay)
    ideal, late = runs[0], runs[d]
    np.testing.assert_array_equal(late.q[:d + 1], ideal.q[:1].repeat(d + 1, axis=0))
    # law (5): RK4 prediction with the plant's sub-steps, exact to rounding. The discrete law
    # predicts with the constant-acceleration model it steers with (delay.py), whose position
    # is off by ~T^3 jerk / 6 a period (jerk up to ~200 rad/s^3 at the lines' corners: ~3e-7
    # rad): the path stays within 1e-5 rad (3e-6 of e(0)) of the ideal one
    tol = 1e-9 if law_name == 'tvsl' else 1e-5
    np.testing.assert_allclose(late.q[d:], ideal.q[:-d], rtol=0, atol=tol)


def test_deadbeat_tvsl_without_prediction_breaks_down_one_period_late():
    """What the issue measured: the deadbeat law of before (no filter, one-step extrapolation),
    commands one period late, exact model. Without the prediction it is driven at the edge of
    its (empty, stability.py) region: the torque swings at the sample rate, 7x what the same
    motion needs (20x before its lines waited for the first command, tvsl_discrete's late
    start); declaring the delay (the prediction) the same law stays smooth."""
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    peaks = {}
    for declared in (0, 1):
        law = DiscreteTvslLaw(setup.model, sc.controller['target_positions'], v_max=2,
                              a_max=4, c_f=[1, 2], sample_time=T, command_delay=declared,
                              steer_rate=math.inf, observer_bandwidth=math.inf, observer_window=2,
                              observer_horizon=1.0)
        with np.errstate(all='ignore'):
            r = simulate(setup.model, law, sample_time=T, duration=3.0, q0=setup.q0,
                         disturbance=setup.disturbance, command_delay=1)
        peaks[declared] = np.max(np.abs(r.u))
    assert peaks[1] < 12.0         # the motion needs ~10.8 N m at its start
    assert peaks[0] > 5 * peaks[1]
    # declared, the deadbeat law is stable only for D^/D in [0.92, 1.11] (stability.py)
    lo, hi = stable_range(1, 0.0, 1.0, 2, 1.0, kappas=np.arange(0.5, 1.5, 0.001))
    assert 0.9 < lo < 0.95 and 1.08 < hi < 1.13


def test_stability_region_closed_forms():
    """d = 0, deadbeat, unfiltered one-sample observer: z^2 - (2 - 2 kappa) z + (1 - kappa),
    stable for kappa < 4/3 by Jury; with the one-step extrapolation the onset is 1.14."""
    for kappa in (0.3, 0.9, 1.2, 1.5):
        z = np.roots([1.0, -(2.0 - 2.0 * kappa), 1.0 - kappa])
        assert spectral_radius(0, kappa, 0.0, 1.0, 1) == pytest.approx(np.max(np.abs(z)),
                                                                         abs=1e-12)
    lo, hi = stable_range(0, 0.0, 1.0, 1, kappas=np.arange(0.1, 2.0, 0.001))
    assert hi == pytest.approx(4.0 / 3.0, abs=2e-3)
    lo2, hi2 = stable_range(0, 0.0, 1.0, 2, 1.0, kappas=np.arange(0.9, 1.3, 0.001))
    assert hi2 == pytest.approx(1.143, abs=2e-3)  # studies/robustness: onset at 1.143


def _docs_words():
    return ' '.join(readme_tables.docs_text().split())


def _edge(stable, inside, outside):
    """The edge of the stable set between `inside` (stable) and `outside`, by bisection."""
    assert stable(inside) and not stable(outside), (inside, outside)
    for _ in range(40):
        mid = 0.5 * (inside + outside)
        inside, outside = (mid, outside) if stable(mid) else (inside, mid)
    return inside


def _region_is(printed, delay, gains):
    """The docs' region '[lo, hi]' (or '(0, hi]': every D^/D down to 1e-3 stable) of the linear
    loop (stability.py) with (rho, beta, window, horizon) = `gains`: each printed end is the
    region's edge rounded to the printed digits, and every D^/D between them is stable."""
    m = re.fullmatch(r'([\[(])(\d+(?:\.(\d+))?), (\d+\.(\d+))\]', printed)
    assert m, printed
    stable = lambda k: spectral_radius(delay, k, *gains) < 1.0  # noqa: E731
    hi = _edge(stable, 1.0, 10.0)
    assert f'{hi:.{len(m[5])}f}' == m[4], (printed, hi)
    if m[1] == '(':
        assert m[2] == '0', printed
        lo = 1e-3
    else:
        lo = _edge(stable, 1.0, 1e-3)
        assert f'{lo:.{len(m[3] or "")}f}' == m[2], (printed, lo)
    assert all(stable(k) for k in np.linspace(lo, hi, 60)[1:-1]), printed
    return lo, hi


def test_stability_regions_are_the_docs():
    """Every region of D^/D the docs print for the discrete TVSL's linear loop
    (core/design/stability.py), read from the docs and held at its printed digits: the
    fixed-gain loop's AUTO_GAINS at d = 0, 1, 2, 3 (and the gains the docs name for them), the
    deadbeat law of earlier versions at d = 0 and 1."""
    from tvsl_control.core.design.stability import law_gains
    words = _docs_words()
    m = re.search(r'at d = 0 no filter, a (\d+)-sample line and rho = (\S+) \(stable for D\^/D in '
                  r'(\[[^]]+\])\); at d = 1 a (\d+)-sample line and rho = (\S+) \((\[[^]]+\])\); '
                  r'from d = 2 a (\d+) rad/s filter, a (\d+)-sample line and rho = (\S+) '
                  r'\((\S+ [^]]+\]) at d = 2, (\S+ [^]]+\]) at d = 3', words)
    assert m, 'the docs no longer state the fixed-gain regions in these words'
    regions = {}
    for d, window, rho, printed in ((0, m[1], m[2], m[3]), (1, m[4], m[5], m[6]),
                                    (2, m[8], m[9], m[10]), (3, m[8], m[9], m[11])):
        law = DiscreteTvslLaw(load_model('planar_2dof'), [0, 0], v_max=2, a_max=4, c_f=1,
                              sample_time=T, command_delay=d)
        assert law.inertia is None  # the fixed-gain loop
        gains = law_gains(law)
        assert (f'{gains[0]:g}', str(gains[2])) == (rho, window), d
        assert (gains[1] == 1.0) == (d < 2)  # 'no filter' below d = 2 ...
        if d >= 2:                           # ... then the printed bandwidth
            assert f'{auto_gains(d, T)[1]:.0f}' == m[7]
        regions[d] = _region_is(printed, d, gains)
    no_delay = re.search(r'at no delay it stays stable for D\^/D in (\[[^]]+\]) \(the deadbeat '
                         r'law of earlier versions: (\[[^]]+\]), its onset (\S+) the nonlinear '
                         r'loop shows too, `test_delay.py`\)', words)
    assert no_delay and no_delay[1] == m[3]
    deadbeat = (0.0, 1.0, 2, 1.0)  # rho = 0, no filter, the one-step extrapolation
    _, onset = _region_is(no_delay[2], 0, deadbeat)
    assert f'{onset:.3f}' == no_delay[3]
    assert re.search(rf"the fixed-gain loop's region reaches D\^/D = {regions[0][1]:.2f}\b", words)
    once = re.search(r'with no delay it diverges once D\^/D > (\S+), and with a delay it is '
                     r'stable only for D\^/D in (\[[^]]+\]) \(d = 1\)', words)
    assert once and once[1] == f'{onset:.2f}'
    _region_is(once[2], 1, deadbeat)


@pytest.mark.parametrize('kappa, stable', [(1.142, True), (1.144, False)])
def test_deadbeat_onset_on_the_nonlinear_loop(kappa, stable):
    """The deadbeat law of earlier versions (one-step extrapolation) at no delay: the nonlinear
    loop's onset is the linear model's 1.143 (8/7) to the printed digit: at D^/D = 1.142 it
    stays on the designed motion to 1e-5 rad, at 1.144 it is 1000x off and growing."""
    gains = dict(steer_rate=math.inf, observer_bandwidth=math.inf, observer_window=2,
                 observer_horizon=1.0)
    tail = _paper000_run(0, kappa, duration=3.0, **gains)
    assert (tail is not None and tail < 1e-4) == stable, tail
    assert stable or tail is None or tail > 1e-3, tail


def _paper000_run(d, kappa, duration=6.0, **gains):
    """max |e - e_design| over the last second (None: diverged)."""
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    law = DiscreteTvslLaw(setup.model.scaled(ModelScale(inertia=kappa)),
                          sc.controller['target_positions'], v_max=2, a_max=4, c_f=[1, 2],
                          sample_time=T, command_delay=d, **gains)
    with np.errstate(all='ignore'):
        try:
            r = simulate(setup.model, law, sample_time=T, duration=duration, q0=setup.q0,
                         disturbance=setup.disturbance, command_delay=d)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            return None
    e = r.q - r.q_d
    if not np.all(np.isfinite(e)) or np.max(np.abs(e)) > 10.0:
        return None
    late = r.t >= duration - 1.0
    tau = r.t[late] - d * T  # the lines start where the first command takes effect
    design = np.column_stack([dz.error_on_line(tau, x.A, x.e0, x.c_f)[0] for x in law.designs])
    return np.max(np.abs(e[late] - design))


@pytest.mark.parametrize('d,kappa,stable', [
    (0, 1.30, True), (0, 1.40, False),   # deadbeat, one-sample observer: onset 4/3
])
def test_derived_region_predicts_the_closed_loop_deadbeat(d, kappa, stable):
    gains = dict(steer_rate=math.inf, observer_bandwidth=math.inf, observer_window=1,
                 observer_horizon=1.0)
    assert (spectral_radius(d, kappa, 0.0, 1.0, 1) < 1.0) == stable
    tail = _paper000_run(d, kappa, duration=3.0, **gains)
    assert (tail is not None and tail < 0.05) == stable, tail


@pytest.mark.parametrize('d,kappa,stable', [(1, 2.39, True), (1, 2.42, False)])
def test_derived_region_predicts_the_closed_loop_fixed_gains(d, kappa, stable):
    """The fixed-gain loop's gains at d = 1 (AUTO_GAINS, no inertia estimate): the linear
    model's region ends at D^/D = 2.408 (the docs' 2.41); the nonlinear loop's onset lies within
    0.02 of it (2.39: 5e-4 rad off the design, 2.42: 0.66 rad)."""
    law = DiscreteTvslLaw(load_model('planar_2dof'), [0, 0], v_max=2, a_max=4, c_f=1,
                          sample_time=T, command_delay=d)
    assert law.inertia is None
    from tvsl_control.core.design.stability import law_gains
    rho, beta, m, H = law_gains(law)
    assert (spectral_radius(d, kappa, rho, beta, m, H) < 1.0) == stable
    tail = _paper000_run(d, kappa, duration=3.0)
    assert (tail is not None and tail < 0.05) == stable, tail


@pytest.fixture(scope='module')
def target_runs():
    """The discrete TVSL's target grid of the README's delay table, both cores: the very runs
    readme_tables prints from (cached, so test_readme's check of that table reuses them)."""
    return {(r['delay'], r['kappa']): r for r in readme_tables.delay_targets_runs()
            if not r['jitter']}


@pytest.fixture(scope='module')
def fixed_runs():
    """The same grid without the inertia estimate: the README's delay-targets-fixed table."""
    return {(r['delay'], r['kappa']): r for r in readme_tables.fixed_gain_runs()
            if not r['jitter']}


@pytest.mark.parametrize('d', [0, 1, 2])
def test_discrete_tvsl_targets_with_delay_and_inertia_error(target_runs, fixed_runs, d):
    """The issue's targets. Tight (D^/D in [0.8, 1.25]): ITAE within 2 % of eq. (12), |de| <=
    1.01 v_max, |dde| <= 1.05 a_max (20 ms windows from 30 ms on), |e| never rising by more
    than 1e-4 rad; wide (D^/D in [0.5, 2]): no divergence, ITAE within 5 %, |dde| <= 1.3 a_max.
    The defaults (the inertia estimate) meet both at d = 0, 1, 2. The fixed-gain loop, where the
    README's delay-targets-fixed table says: both at d = 0; at d = 1 all but the rise (d(t) is
    rejected a period later: the residual wobble of joint 2 late in the motion makes |e| rise by
    up to 1e-3 rad); at d = 2 the ITAE and the rise are missed, the peaks hold, and the ITAE is
    +8.6 % at D^/D = 0.5."""
    for kappa in (0.8, 1.0, 1.25):
        assert study.meets(target_runs[(d, kappa)], study.TIGHT), (d, kappa)
        r = fixed_runs[(d, kappa)]
        if d == 0:
            assert study.meets(r, study.TIGHT), (d, kappa)
        elif d == 1:
            assert study.meets(r, {k: v for k, v in study.TIGHT.items() if k != 'rise'})
            assert np.all(r['largest_rise'] < 1e-3), r['largest_rise']
            assert not study.meets(r, study.TIGHT)
        else:
            assert not r['diverged'] and np.all(r['acceleration_ratio'] <= 1.05)
            assert np.all(np.abs(r['itae_ratio'] - 1.0) <= 0.06)
            assert not study.meets(r, study.TIGHT)
    for kappa in (0.5, 2.0):
        assert study.meets(target_runs[(d, kappa)], study.WIDE), (d, kappa)
        r = fixed_runs[(d, kappa)]
        if d < 2:
            assert study.meets(r, study.WIDE), (d, kappa)
        else:
            assert study.meets(r, {**study.WIDE, 'itae': 0.10}), (d, kappa)


def test_discrete_tvsl_survives_a_jittering_delay():
    """The real delay one period longer or shorter than declared on 10 % of the steps: the
    defaults meet the jitter target (never diverges, ITAE within 5 % of eq. (12)) at a declared
    d of 0, 1 and 2; without the inertia estimate at 0 and 1, and within 10 % at 2 (whose ITAE
    without jitter is already +5.2 % at D^/D = 0.8: the README's delay-targets-fixed table)."""
    for runs, d2 in ((readme_tables.delay_targets_runs(), 0.05),
                     (readme_tables.fixed_gain_runs(), 0.10)):
        jittered = [r for r in runs if r['jitter']]  # README's rows
        assert sorted((r['delay'], r['kappa'], r['jitter']) for r in jittered) == \
            [(d, k, 0.1) for d in (0, 1, 2) for k in (0.8, 1.25)]
        for r in jittered:
            assert not r['diverged'], r
            assert np.all(np.abs(r['itae_ratio'] - 1.0) <= (0.05 if r['delay'] < 2 else d2)), r


def test_paper001_laws_one_period_late_degrade_gracefully_with_the_prediction():
    """DLSMC and DTSMC one period late, declaring the delay (the prediction on their nominal
    model, D^ = 0.95 D ...): no divergence, and the rms error after 3 s within 3x that of the
    ideal loop. (The prediction does not beat ignoring a one-period delay here: with paper
    001's model errors and friction the prediction error costs about what the delay does --
    README, delay-findings.)"""
    runs = readme_tables.dsmc_prediction_runs()  # the README's delay-findings runs (cached)
    for law in ('dlsmc', 'dtsmc'):
        ideal, late = runs[(law, 0, 0)], runs[(law, 1, 1)]
        assert not late['diverged'] and not ideal['diverged']
        assert np.all(late['rms_error_steady'] <= 3.0 * ideal['rms_error_steady']), \
            (late['rms_error_steady'], ideal['rms_error_steady'])


def test_command_delay_parameter_is_checked():
    sc = load_scenario('paper000')
    with pytest.raises(ParameterError, match='command_delay'):
        build_law({**sc.controller, 'command_delay': -1})
    with pytest.raises(ParameterError, match='steer_rate'):
        build_law({**sc.controller, 'law': 'tvsl_discrete', 'tvsl.steer_rate': -1.0})
    law = build_law({**sc.controller, 'command_delay': 1})
    assert isinstance(law, DelayCompensated) and law.delay == 1
    disc = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 2})
    assert isinstance(disc, TvslLaw) and disc.delay == 2
    # the observer's reading point: 0 is the delay's choice (AUTO_GAINS_ESTIMATE with the
    # inertia estimate, the default; AUTO_GAINS without), else as set; never below 0
    assert disc.inertia is not None and disc.observer.horizon == 4.3
    three = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 3})
    assert three.observer.horizon == pytest.approx(5.3, abs=1e-12)
    fixed = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 2,
                       **study.FIXED_GAINS})
    assert fixed.inertia is None and fixed.observer.horizon == 0.5
    one = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 1})
    assert (one.observer.horizon, one.observer.window) == (3.8, 8)
    assert one.observer.beta == pytest.approx(0.3, rel=1e-12)
    set_ = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 1,
                      'tvsl.observer_horizon': 2.5, 'tvsl.observer_bandwidth': 180.0})
    assert set_.observer.horizon == 2.5
    assert set_.observer.beta == pytest.approx(1 - math.exp(-180.0 * T), rel=1e-12)
    with pytest.raises(ParameterError, match='observer_horizon'):
        build_law({**sc.controller, 'law': 'tvsl_discrete', 'tvsl.observer_horizon': -1.0})


def test_the_defaults_meet_the_envelope_and_the_fixed_gain_loop_does_not():
    """README, "Command delay": with the defaults (the online inertia estimate and the gains the
    law picks with it, AUTO_GAINS_ESTIMATE) every run of paper 000's envelope meets its target,
    d = 0, 1, 2, D^/D in [0.5, 2] and the jittering delay included, and so does every d = 2 run
    of the URDF arm's. Without the
    estimate (FIXED_GAINS, the fixed-gain loop) d = 1 misses the tight band (the rise of |e|),
    and the estimate's d = 1 gains with the estimate off put D^/D = 2 above the wide band's
    1.3 a_max: no fixed gains found meet both bands at d = 1 (the README's trade-off)."""
    runs = list(readme_tables.delay_targets_runs())
    assert len(runs) == 21 and {r['delay'] for r in runs} == {0, 1, 2}
    # the URDF arm's table takes ~16 s (readme_tables makes it, the bench holds every run): here
    # its d = 2 runs, where the fixed-gain loop misses (test_xarm7_envelope's sample, shared)
    from test_xarm7_envelope import sample_runs
    runs += [r for r in sample_runs()[0].values() if r['delay'] == 2 and r['law'] ==
             'tvsl_discrete' and not r['gains']]
    assert len(runs) == 28
    for r in runs:
        name, target = study.target_of(r)
        assert study.meets(r, target), (r['arm'], r['delay'], r['kappa'], name, r)
    fixed = {(r['delay'], r['kappa']): r for r in readme_tables.fixed_gain_runs()
             if not r['jitter']}
    assert fixed[(1, 1.0)]['gains'] == 'fixed'
    assert not study.meets(fixed[(1, 1.0)], study.TIGHT)
    assert not study.meets(fixed[(2, 1.0)], study.TIGHT)
    rho, beta, window, horizon = AUTO_GAINS_ESTIMATE[1]
    sc = load_scenario('paper000')
    ctl = {**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 1, **study.FIXED_GAINS,
           'tvsl.steer_rate': -math.log(rho) / T, 'tvsl.observer_bandwidth':
           -math.log1p(-beta) / T, 'tvsl.observer_window': window,
           'tvsl.observer_horizon': horizon, 'model_scale.inertia': 2.0}
    setup = build_plant(sc.plant)
    law = build_law(ctl, q_start=setup.q0)
    assert law.inertia is None
    r = simulate(setup.model, law, sample_time=T, duration=1.0, q0=setup.q0, dq0=setup.dq0,
                 disturbance=setup.disturbance, command_delay=1)
    ts, acc = windowed_acceleration(r.t, r.dq, ACCELERATION_WINDOW)
    assert np.max(np.abs(acc[ts >= study.SETTLE]) / law.a_max) > 1.3


def test_eq12_of_the_designed_lines_is_what_the_target_rows_compare_with(target_runs):
    r = target_runs[(0, 1.0)]
    designs = dz.design_lines([math.pi, math.pi / 3], [2, 2], [4, 4], [1, 2])
    J = np.array([dz.itae(x.A, x.e0, x.c_f, horizon=6.0) for x in designs])
    np.testing.assert_allclose(r['itae'] / r['itae_ratio'], J, rtol=1e-12)


def test_the_docs_gains_table_is_auto_gains_with_the_estimate():
    """docs/results.md's table of the law's gains with the inertia estimate, every cell: rho and
    beta as AUTO_GAINS_ESTIMATE holds them, steer_rate / observer_bandwidth at T = 2 ms to the
    printed integer (auto_gains), window, and the horizon (d >= 2: 'd + 2.3', checked at d = 2..5).
    Fails if a gain or the table changes alone."""
    text = readme_tables.docs_text()
    head = ('| d [periods] | rho (steer_rate at T = 2 ms) | beta (observer_bandwidth) | window | '
            'horizon [steps] |')
    lines = text[text.index(head):].splitlines()[2:5]
    rows = [[c.strip() for c in ln.strip().strip('|').split('|')] for ln in lines]
    assert [r[0] for r in rows] == ['0', '1', 'd >= 2']
    T = 0.002
    for d, cells in zip((0, 1, 2), rows):
        rho, beta, window, horizon = AUTO_GAINS_ESTIMATE[d]
        steer, band, w, h = auto_gains(d, T, True)
        m = re.fullmatch(r'([0-9.]+)(?: \(([0-9]+) 1/s\))?', cells[1])
        assert m and float(m.group(1)) == rho, cells
        if m.group(2):
            assert f'{steer:.0f}' == m.group(2), (steer, cells)
        if beta == 1.0:
            assert cells[2] == '1, no filter' and band == math.inf
        else:
            m = re.fullmatch(r'([0-9.]+)(?: \(([0-9]+) rad/s\))?', cells[2])
            assert m and float(m.group(1)) == beta, cells
            if m.group(2):
                assert f'{band:.0f}' == m.group(2), (band, cells)
        assert int(cells[3]) == window == w
        if d < 2:
            assert float(cells[4]) == horizon == h
        else:
            (extra,) = re.fullmatch(r'd \+ ([0-9.]+)', cells[4]).groups()
            for dd in range(2, 6):
                assert auto_gains(dd, T, True)[3] == pytest.approx(dd + float(extra), abs=1e-12)
