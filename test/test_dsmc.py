"""DLSMC / DTSMC (paper 001): the laws against Gao's reaching law, and section 5 in closed loop."""
import re

import numpy as np
import pytest

from tools import readme_tables
from tvsl_control.core.design.errors import DesignError
from tvsl_control.core.control.dsmc import DsmcLaw, signed_power
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.params.tables import ParameterError, build_law
from tvsl_control.core.sim.scenario import load_scenario

T = 0.002
DELTA_D = np.array([[1, 0.1, 0], [0.1, 1, 0], [0, 0, 1.0]])


class ConstantAcceleration:
    """q_d = a t^2 / 2: dX_d(k) is exactly a T, as the Euler model (6) assumes (eq. 25)."""

    def __init__(self, a):
        self.a = np.asarray(a, dtype=float)

    def __call__(self, t):
        return 0.5 * self.a * t * t, self.a * t, self.a


@pytest.mark.parametrize('terminal', [False, True])
def test_laws_23_and_39_give_gaos_reaching_law_on_the_euler_model(terminal):
    """With D^ = D and no disturbance, s(k+1) = (1 - h T) s(k) - T eps sgn(s(k)) (eq. 15)."""
    arm = load_model('scara_3dof')
    ref = ConstantAcceleration([0.4, -0.3, 0.1])
    lam, h, p = np.array([3.0, 3.0, 3.0]), np.array([2.0, 2.0, 2.0]), 0.6
    rng = np.random.default_rng(3)
    for _ in range(100):
        law = DsmcLaw(arm, ref, sample_time=T, lam=lam, h=h, delta_a=[5, 6, 5], delta_d=DELTA_D,
                      p=p, terminal=terminal)
        law.start(0.0, np.zeros(3), np.zeros(3))
        q = rng.uniform(-1, 1, 3)
        dq = rng.uniform(-2, 2, 3)
        out = law.step(0.0, q, dq)
        ddq = arm.forward_dynamics(q, dq, out.u)  # eq. (6): Euler step of the true model
        q_d1, dq_d1, _ = ref(T)
        e_p1 = (q + T * dq) - (0.0 + T * 0.0 + 0.0)  # q_d(0) = 0, dq_d(0) = 0 for this reference
        e_v1 = dq + T * ddq - dq_d1
        s1 = e_v1 + lam * (signed_power(e_p1, p) if terminal else e_p1)
        expected = (1 - h * T) * out.s - T * out.gain * np.sign(out.s)
        np.testing.assert_allclose(s1, expected, atol=1e-9)
        # the gain is eq. (51) / (52)
        e_v = dq
        ahead = lam / T * signed_power(q + T * dq, p) if terminal else lam * e_v
        eps = np.array([5, 6, 5]) + DELTA_D @ np.abs(-ref.a + ahead) + h * np.abs(out.s)
        np.testing.assert_allclose(out.gain, eps, rtol=1e-12)


def test_signed_power_is_the_real_odd_root():
    x = np.array([-8.0, -1.0, 0.0, 1.0, 32.0])
    np.testing.assert_allclose(signed_power(x, 3 / 5), [-(8 ** 0.6), -1, 0, 1, 8.0])


def _run(name, T, duration=10.0, **controller):
    sc = load_scenario(name).with_overrides(plant={'sample_time': T},
                                            controller={'sample_time': T, **controller})
    r = sc.simulate(duration=duration)
    late = r.t > 3.0  # after the transient
    e = r.q - r.q_d
    return r, late, np.sqrt(np.mean(e[late] ** 2, axis=0))


@pytest.fixture(scope='module')
def section5():
    """Paper 001's section 5 at T = 2, 4, 40 ms, 10 s, per (law, T): the rows readme_tables
    prints its reproduction table from (reproduce.paper001_rows: the same scenarios and
    overrides as `_run`, rms over t > 3 s, max|s| there, eq. (17) with the largest steady-state
    gain, max|u| and total variation of u over the whole run), cached, so the six 10 s runs are
    simulated once in a make test, not here and again for the README."""
    rows = {(r['law'], r['T']): r for r in readme_tables.paper001()}
    return lambda name, T: {k: np.asarray(v) if isinstance(v, list) else v
                            for k, v in rows[name.split('_')[1], T].items()}


def _printed(pattern):
    """The numbers the docs' paper001-findings print where `pattern` (a regex over the section's
    words, one group per number) matches: the literal a test holds, not the generator's."""
    words = ' '.join(readme_tables.section(readme_tables.docs_text(), 'paper001-findings').split())
    m = re.search(pattern, words)
    assert m, (pattern, words)
    return m.groups()


def _span_is(values, lo, hi, decimals, margin=0.0):
    """min and max of `values` print as the docs' 'lo-hi' at the docs' digits, or with `margin`
    (a figure from DTSMC's runs: the host-rounding margin the docs state) within it of them."""
    got = (float(np.min(values)), float(np.max(values)))
    if margin:
        assert all(abs(g - float(p)) <= margin * max(abs(g), abs(float(p)))
                   for g, p in zip(got, (lo, hi))), (got, lo, hi, margin)
    else:
        assert f'{got[0]:.{decimals}f}' == lo and f'{got[1]:.{decimals}f}' == hi, \
            (np.round(values, decimals + 2), lo, hi)


def _dtsmc_margin() -> float:
    """The margin the docs state for the findings' figures from DTSMC's runs (host rounding)."""
    words = ' '.join(readme_tables.docs_text().split())
    return float(re.search(r"their figures from DTSMC's runs \(.*?\) within (\d+) %", words)[1]) / 100


def test_section5_both_laws_track_with_s_in_the_predicted_band(section5):
    rows = [section5(name, T) for name in ('paper001_dlsmc', 'paper001_dtsmc')
            for T in (0.002, 0.004, 0.04)]
    for r in rows[:1] + rows[3:4]:
        assert np.all(r['rms_error_late'] < 5e-3), r['law']  # [rad, rad, m], references ~1 rad
        assert np.all(np.isfinite(r['max_abs_torque']))  # np.max propagates a NaN of any u
    # eq. (17) with the largest steady-state gain; model errors (D^ = 0.95 D ...) and d(t)
    # are outside the band's derivation: the docs print the measured span of max|s| / band
    # over both laws and the three T, and this holds it at its printed digits
    lo, hi = _printed(r'\|s\| stays within (\d+\.\d)-(\d+\.\d)x the band of eq\. \(17\)')
    _span_is([s / b for r in rows for s, b in zip(r['max_abs_s_late'], r['band_eq17'])],
             lo, hi, 1, _dtsmc_margin())


def test_section5_dtsmc_tracks_better_with_larger_torques(section5):
    """Paper 001: "DTSMC presents a better transient response and smaller tracking error", held
    at the factor the docs print (rms over t > 3 s, per joint, T = 2 ms)."""
    rl, rt = section5('paper001_dlsmc', 0.002), section5('paper001_dtsmc', 0.002)
    lo, hi = _printed(r'DTSMC tracks (\d+)-(\d+)x better than DLSMC')
    margin = _dtsmc_margin()
    _span_is(rl['rms_error_late'] / rt['rms_error_late'], lo, hi, 0, margin)
    e_t, e_l, u_t, u_l = _printed(r'\(rms error (\S+) vs (\S+) rad on joint 1 at T = 2 ms\), '
                                  r'with much larger torques in the first steps '
                                  r'\((\d+\.\d) kN m vs (\d+) N m on joint 1\)')
    assert f"{rl['rms_error_late'][0]:.1e}" == e_l and f"{rl['max_abs_torque'][0]:.0f}" == u_l
    assert abs(rt['rms_error_late'][0] - float(e_t)) <= margin * float(e_t)
    assert abs(rt['max_abs_torque'][0] / 1e3 - float(u_t)) <= margin * float(u_t)
    # "... while the control signal values are high in the first steps" and it chatters more
    # ('chattering': the total variation sum |u(k+1) - u(k)|)
    assert np.all(rt['max_abs_torque'] > rl['max_abs_torque'])
    assert np.all(rt['chattering'] > rl['chattering'])


def test_section5_longer_sampling_time_tracks_worse(section5):
    """Figs. 7-8: T = 0.04 s against T = 0.004 s, the growth of the rms error per joint at the
    factors the docs print."""
    dl_lo, dl_hi, dt_lo, dt_hi = _printed(r'grows (\d+)-(\d+)x \(DLSMC\) and '
                                          r'(\d+)-(\d+)x \(DTSMC\)')
    for name, (lo, hi), margin in (('paper001_dlsmc', (dl_lo, dl_hi), 0.0),
                                   ('paper001_dtsmc', (dt_lo, dt_hi), _dtsmc_margin())):
        fast = section5(name, 0.004)['rms_error_late']
        slow = section5(name, 0.04)['rms_error_late']
        assert np.all(slow > fast), (fast, slow)
        _span_is(slow / fast, lo, hi, 0, margin)


def test_boundary_layer_reduces_chattering():
    r_sign, _, _ = _run('paper001_dlsmc', 0.002, duration=4.0)
    r_bl, _, rms_bl = _run('paper001_dlsmc', 0.002, duration=4.0, **{'dsmc.boundary': [0.01] * 3})
    tv = lambda u: np.sum(np.abs(np.diff(u, axis=0)), axis=0)
    assert np.all(tv(r_bl.u) < 0.5 * tv(r_sign.u))
    assert np.all(rms_bl < 2e-2)  # the price: a wider band (delta of eq. 47 ~ band)


@pytest.mark.parametrize('change, rule', [
    ({'dsmc.h': [-2.0]}, 'must be > 0'),
    ({'dsmc.h': [600.0]}, r'1 - h T'),
    ({'dsmc.lambda': [3.0, 3.0]}, 'expected 1 or one per joint'),
    ({'dsmc.delta_d': [1.0, 0.0]}, 'n\\*n'),
    ({'dsmc.p': 0.5}, 'odd integers'),
    ({'law': 'dtsmc', 'dsmc.p': 0.5}, 'odd integers'),
    ({'dsmc.band_max': [0.01, 0.01, 0.01], 'sample_time': 0.04}, 'T_max'),
])
def test_invalid_dsmc_parameters_are_refused_naming_the_rule(change, rule):
    base = dict(load_scenario('paper001_dlsmc').controller)
    if change.get('law') != 'dtsmc' and 'dsmc.p' in change:
        base['law'] = 'dtsmc'
    with pytest.raises(ParameterError, match=rule) as info:
        build_law({**base, **change})
    assert isinstance(info.value, ValueError)


def test_band_max_accepts_a_sample_time_below_T_max():
    """T_max of eq. (34), 2 Delta / (eps_max + h Delta + delta_A), by hand for paper 001's
    section 5 with Delta = 0.05 rad/s: eps_max = delta_A + delta_D |ddq_d| + h Delta (eq. 31 on
    the surface, |ddq_d| = amplitude w^2 = [1, 1, 0.2]) gives joint 2's 0.1 / 13.3 = 7.5188 ms,
    the bound: T = 7.51 ms is accepted, 7.52 ms refused naming it. At T = 2 ms the closed loop
    keeps |s| inside the band after the transient (measured max 0.021 rad/s, joint 2). (Not a
    promise up to T_max: at 7.5 ms the model error of section 5 puts joint 2 at 0.060.)"""
    base = dict(load_scenario('paper001_dlsmc').controller)
    band = np.full(3, 0.05)
    d_a, h = np.array(base['dsmc.delta_a']), np.array(base['dsmc.h'])
    acc = np.abs(base['reference.amplitude']) * np.array(base['reference.frequency']) ** 2
    eps = d_a + np.reshape(base['dsmc.delta_d'], (3, 3)) @ acc + h * band
    t_max = np.min(2 * band / (eps + h * band + d_a))
    assert t_max == pytest.approx(0.1 / 13.3, rel=1e-12)
    assert isinstance(build_law({**base, 'dsmc.band_max': band.tolist(),
                                 'sample_time': 0.00751}), DsmcLaw)
    with pytest.raises(ParameterError, match=r'T_max = 0\.0075188 s of eq\. \(34\)'):
        build_law({**base, 'dsmc.band_max': band.tolist(), 'sample_time': 0.00752})
    r, late, _ = _run('paper001_dlsmc', T, duration=6.0, **{'dsmc.band_max': band.tolist()})
    assert np.all(np.max(np.abs(r.s[late]), axis=0) < band)


def test_dsmc_law_rejects_bad_construction():
    arm = load_model('scara_3dof')
    with pytest.raises(DesignError):
        DsmcLaw(arm, [0, 0, 0], sample_time=0.0, lam=3, h=2, delta_a=5, delta_d=np.eye(3))
