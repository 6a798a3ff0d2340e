"""TVSL laws (paper 000): the laws' algebra, and the closed loop against eqs. (7)-(12).

Tolerances: the printed law (5) is a continuous-time law; sampled with a zero-order hold its
excess over eq. (12) is O(T) (sign switching at the sample rate), so the test asserts the excess
shrinks with T and is within 2 % at T = 0.1 ms, as the issue asks. The discrete law is checked
against the promises of the issue at T = 2 ms.
"""
import math

import numpy as np
import pytest

from tvsl_control.cli import reproduce
from tools import readme_tables
from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.sim.disturbance import Disturbance
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.core.control.tvsl import TvslLaw
from tvsl_control.core.control.tvsl_discrete import DiscreteTvslLaw, auto_gains

E0 = np.array([math.pi, math.pi / 3])
CF = np.array([1.0, 2.0])
HORIZON = 6.0  # [s]; the ITAE of eq. (12) is truncated at the same horizon (design.itae)


def _closed_form_itae():
    return np.array([dz.itae(d.A, d.e0, d.c_f, horizon=HORIZON)
                     for d in dz.design_lines(E0, 2.0, 4.0, CF)])


def _excess(law: str, T: float):
    """Paper 000's example with `law` at T (plant and controller), over HORIZON: the excess of
    the measured ITAE, max|de|, max|dde| over eq. (12), v_max = 2, a_max = 4, and the rise.

    The run is readme_tables' cached one (reproduce.paper000_rows: the same scenario, the same
    overrides, substeps 1 below 1 ms and arm_sim's default 4 above, the same 6 s): in one
    make test the README's paper000 sections and these tests share it instead of simulating it
    twice. Only its measured values are taken; the reference they are held to is this file's
    own (E0, CF, the limits), not the design the rows were printed with."""
    assert reproduce.HORIZON == HORIZON
    rows = readme_tables.paper000(law, T)
    measured = lambda key: np.array([r[key] for r in rows])
    return (measured('itae') / _closed_form_itae() - 1.0,
            measured('max_abs_velocity') / 2.0 - 1.0,
            measured('max_abs_acceleration') / 4.0 - 1.0,
            measured('largest_rise'))


def _random_state(rng, n):
    return rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)


@pytest.mark.parametrize('tau', [0.0, 0.3, 0.7, 2.0])
def test_law5_gives_the_lyapunov_derivative_of_the_paper(tau):
    """With u of law (5) and an exact model, s'D s_dot + s'D_dot s/2 = -sum gamma|s| - s'd."""
    rng = np.random.default_rng(1)
    arm = load_model('planar_2dof')
    gamma = np.array([0.3, 0.4])
    for _ in range(50):
        q, dq = _random_state(rng, 2)
        law = TvslLaw(arm, [0.2, -0.4], v_max=2, a_max=4, c_f=CF, gamma=gamma)
        law.start(0.0, q - dq * 0, np.zeros(2))
        out = law.step(tau, q, dq)
        d = rng.uniform(-0.3, 0.3, 2)
        ddq = arm.forward_dynamics(q, dq, out.u - d)
        c, dc = law.slope(tau)
        e = q - law.reference.position
        s = dq + c * e
        s_dot = ddq + c * dq + dc * e
        D, C = arm.inertia(q), arm.coriolis(q, dq)
        D_dot = C + C.T  # Christoffel C: D_dot = C + C^T
        v_dot = s @ D @ s_dot + 0.5 * s @ D_dot @ s
        assert v_dot == pytest.approx(-np.sum(gamma * np.abs(s)) - s @ d, abs=1e-9)
        np.testing.assert_allclose(out.s, s, atol=1e-12)


def test_law6_makes_s_dot_the_switching_term():
    """Law (6): s_dot = -zeta sgn(s) - D^-1 d exactly (exact model)."""
    rng = np.random.default_rng(2)
    arm = load_model('planar_2dof')
    zeta = np.array([1.5, 2.5])
    for _ in range(50):
        q, dq = _random_state(rng, 2)
        law = TvslLaw(arm, [0.1, 0.2], v_max=2, a_max=4, c_f=CF, zeta=zeta, form='identity')
        law.start(0.0, q, np.zeros(2))
        out = law.step(0.4, q, dq)
        d = rng.uniform(-0.3, 0.3, 2)
        ddq = arm.forward_dynamics(q, dq, out.u - d)
        c, dc = law.slope(0.4)
        e = q - law.reference.position
        s_dot = ddq + c * dq + dc * e
        expected = -zeta * np.sign(out.s) - np.linalg.solve(arm.inertia(q), d)
        np.testing.assert_allclose(s_dot, expected, atol=1e-9)


def test_no_reaching_phase_the_motion_starts_on_the_line():
    sc = load_scenario('paper000')
    r = sc.with_overrides(controller={'law': 'tvsl_discrete'}).simulate(duration=0.5)
    assert np.all(r.s[0] == 0.0)
    # step 1 pays for the disturbance not yet estimated: |s| ~ T |D^-1 d(0)| ~ 1e-2 rad/s
    s1 = np.max(np.abs(r.s[1]))
    assert 1e-3 < s1 < 0.02
    # then steered back at the rate asked, s(k+1) = rho s(k) (rho = 0.65 at d = 0), while the
    # observer learns d(t): within 10 % of rho^k plus the observer's floor
    rho = math.exp(-auto_gains(0, 2e-3)[0] * 2e-3)
    k = np.arange(1, 16)
    assert np.all(np.max(np.abs(r.s[1:16]), axis=1) <= 1.1 * s1 * rho ** (k - 1) + 5e-5)
    assert np.max(np.abs(r.s[16:])) < 1e-4  # from 30 ms on, on the line (|de| ~ 1 rad/s)


def test_boundary_layer_replaces_the_sign():
    arm = load_model('planar_2dof')
    law = TvslLaw(arm, [0.0, 0.0], v_max=2, a_max=4, c_f=1, gamma=0.5, boundary=0.1)
    law.start(0.0, [1.0, 1.0], [0.0, 0.0])
    pure = TvslLaw(arm, [0.0, 0.0], v_max=2, a_max=4, c_f=1, gamma=0.5)
    pure.start(0.0, [1.0, 1.0], [0.0, 0.0])
    q, dq = np.array([0.9, 1.0]), np.array([-0.05, 0.02])
    a, b = law.step(0.2, q, dq), pure.step(0.2, q, dq)
    # u differs by gamma (sgn(s) - s / (|s| + delta))
    np.testing.assert_allclose(b.u - a.u, -0.5 * (np.sign(a.s) - a.s / (np.abs(a.s) + 0.1)),
                               atol=1e-12)


def test_printed_law5_approaches_the_paper_as_T_shrinks():
    rows = {T: _excess('tvsl', T) for T in (2e-3, 5e-4, 1e-4)}
    for k, name in enumerate(('itae', 'velocity', 'acceleration', 'rise')):
        worst = [np.max(np.maximum(rows[T][k], 0.0)) for T in (2e-3, 5e-4, 1e-4)]
        if name == 'velocity':  # joint 1 rides its velocity limit: never above it here
            assert max(worst) <= 1e-3, worst
        else:
            assert worst[0] > worst[1] > worst[2], (name, worst)
    itae, vel, acc, rise = rows[1e-4]
    assert np.all(itae < 0.02) and np.all(vel < 0.02) and np.all(acc < 0.02)
    assert np.all(itae > -0.02)  # not better than the optimum either
    assert np.max(rise) < 0.02 * (math.pi / 3)


def test_discrete_tvsl_keeps_the_promises_at_2ms():
    # the promises as the README states them: ITAE within 0.015 % of eq. (12), |de| <= v_max,
    # |dde| <= 1.0017 a_max (its first 20 ms, before the observer has learnt d(t); from 30 ms on
    # <= 0.99 a_max: test_delay), no rise of |e| above 1e-5 rad (measured: 1.5e-4, -1.2e-4,
    # 1.0017, 5.2e-6); the measured figures themselves are the README's generated text
    itae, vel, acc, rise = _excess('tvsl_discrete', 2e-3)
    assert np.all(np.abs(itae) < 1.5e-4)
    assert np.all(vel <= 0.0)
    assert np.all(acc <= 0.002)
    assert np.all(rise <= 1e-5)


def test_discrete_tvsl_is_robust_to_paper001_model_errors():
    scale = {'model_scale.inertia': 0.95, 'model_scale.coriolis': 0.8,
             'model_scale.gravity': 0.9, 'model_scale.friction': 0.95}
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete', **scale})
    m = sc.simulate(duration=HORIZON).metrics()
    assert np.all(np.abs(m.itae / _closed_form_itae() - 1) < 0.01)
    assert np.all(m.max_abs_velocity <= 2.0 * 1.01)
    assert np.all(m.max_abs_acceleration <= 4.0 * 1.05)
    assert np.all(m.largest_rise <= 1e-5)
    # the printed law with gamma = d_max does not cover a 10 % gravity error: it is the
    # disturbance observer, not luck, that keeps the discrete law on its line
    printed = load_scenario('paper000').with_overrides(controller={'law': 'tvsl', **scale})
    assert np.max(printed.simulate(duration=HORIZON).metrics().largest_rise) > 0.05


@pytest.mark.parametrize('discrete, bound', [(False, 3e-3), (True, 1e-5)])
def test_zero_initial_error_holds_the_joint(discrete, bound):
    """A joint that starts on its target (the trivial case of eq. 2) is held on its final line
    s = de + c_f e while the other joint moves 0.8 rad, shaking it through the coupling, and
    paper 000's d(t) pushes both (gamma = d_max): in a closed loop at T = 1 ms joint 1 stays
    within `bound` of its target (measured: 1.4e-3 rad for law (5), whose sign switching at
    the sample rate is O(T); 4.0e-6 rad for the discrete law, in its first steps, before the
    observer has learnt d(t)), and the discrete law's error then decays along that line (to
    7.5e-8 rad at 3 s; a line left at c = 0, s = de, would keep it: 3.3e-6)."""
    from tvsl_control.core.sim.loop import simulate
    arm = load_model('planar_2dof')

    def law():
        return (DiscreteTvslLaw if discrete else TvslLaw)(
            arm, [0.5, 0.2], v_max=2, a_max=4, c_f=1, gamma=[0.3, 0.4], sample_time=1e-3)
    designs = law().start(0.0, [0.5, 1.0], [0.0, 0.0])
    assert designs[0].branch == 'none' and designs[1].branch in dz.BRANCHES
    r = simulate(arm, law(), sample_time=1e-3, duration=3.0, q0=[0.5, 1.0],
                 disturbance=Disturbance([0.3, 0.4], [10.0, 5.0]))
    e = np.abs(r.q - r.q_d)
    assert np.max(e[:, 0]) < bound, np.max(e[:, 0])
    if discrete:
        assert e[-1, 0] < 0.1 * np.max(e[:, 0]), e[-1, 0]  # measured 0.019 (exp(-c_f t))
    assert e[-1, 1] < 0.06 * 0.8  # joint 2 on its way in (0.044 of its 0.8 rad left at 3 s)


def test_effort_limits_saturate_and_report():
    arm = load_model('planar_2dof')
    law = TvslLaw(arm, [0.0, 0.0], v_max=2, a_max=4, c_f=1, gamma=0.1, effort_limits=[1.0, 50])
    law.start(0.0, [3.0, 1.0], [0.0, 0.0])
    out = law.step(0.0, np.array([3.0, 1.0]), np.zeros(2))
    assert abs(out.u[0]) == pytest.approx(1.0) and out.saturated[0] and not out.saturated[1]


def test_a_retuned_law_resumes_the_same_motion():
    """A live gain change (a new law object) keeps t0, e(0) and the step memory."""
    from tvsl_control.core.params.tables import build_law
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    q0 = np.array([3.9269908169872414, 1.4959965017094252])
    old = build_law(sc.controller, q_start=q0)
    old.start(0.0, q0, np.zeros(2))
    a = old.step(0.0, q0, np.zeros(2))
    old.step(0.002, q0 + 1e-6, np.array([-1e-3, -1e-3]))
    new = build_law({**sc.controller, 'model_scale.inertia': 0.9}, q_start=q0)
    new.resume(old)
    assert new.t0 == old.t0 and [d.A for d in new.designs] == [d.A for d in old.designs]
    x = (0.004, q0 + 2e-6, np.array([-2e-3, -2e-3]))
    # the new gain is used at once (tvsl.gamma, which this law ignores, would prove nothing)
    assert np.max(np.abs(new.step(*x).u - old.step(*x).u)) > 1e-3
    assert np.all(np.isfinite(a.u))
    # law (5), which uses gamma: the same motion (t0, line) and u differs by exactly
    # -(gamma_new - gamma_old) sgn(s) (its switching term), nothing else
    sc5 = sc.with_overrides(controller={'law': 'tvsl'})
    old5 = build_law(sc5.controller, q_start=q0)
    old5.start(0.0, q0, np.zeros(2))
    old5.step(0.0, q0, np.zeros(2))
    new5 = build_law({**sc5.controller, 'tvsl.gamma': [1.0, 1.0]}, q_start=q0)
    new5.resume(old5)
    a5, b5 = old5.step(*x), new5.step(*x)
    np.testing.assert_allclose(b5.s, a5.s, rtol=0, atol=0)
    np.testing.assert_allclose(b5.u - a5.u, -(1.0 - np.array([0.3, 0.4])) * np.sign(a5.s),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize('estimate', [False, True])
@pytest.mark.parametrize('inertia', [0.7, 1.1])
def test_discrete_tvsl_keeps_eq12_with_the_inertia_off(inertia, estimate):
    """D^/D = 0.7 and 1.1: within 1 % of eq. (12), the fixed-gain loop (inside its region
    [0.28, 2.06], core/design/stability.py) and the default with its inertia estimate alike."""
    sc = load_scenario('paper000').with_overrides(
        controller={'law': 'tvsl_discrete', 'model_scale.inertia': inertia,
                    'tvsl.inertia_estimate': estimate})
    m = sc.simulate(duration=HORIZON).metrics()
    assert np.all(np.abs(m.itae / _closed_form_itae() - 1) < 0.01)


def test_discrete_tvsl_uses_the_torque_that_was_really_applied():
    """20 % of the commands arrive late (the plant holds the previous one): told the applied
    torque, the observer does not mistake it for a disturbance, the inertia estimate stays
    nearer 1 on this exact model and the motion stays optimal. Without `applied` (the law's own record,
    `applied_effort: commands`) the estimate takes the late commands for an inertia error and
    drifts from 1 (docs/user-guide.md, "Use it on your own robot")."""
    from tvsl_control.core.sim import integrate
    from tvsl_control.core.sim.metrics import itae
    from tvsl_control.core.params.tables import build_law, build_plant

    def run(reported: bool):
        sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
        plant = build_plant(sc.plant)
        law = build_law(sc.controller, q_start=plant.q0)
        T, N = plant.sample_time, int(HORIZON / plant.sample_time) + 1
        q, dq, held = plant.q0.copy(), np.zeros(2), np.zeros(2)
        data = plant.model.create_data()
        law.start(0.0, q, dq)
        e = np.empty((N, 2))
        late = np.random.default_rng(0).random(N) < 0.2
        for k in range(N):
            out = law.step(k * T, q, dq, applied=held if k and reported else None)
            e[k] = q - out.q_d
            if not late[k]:  # a late command: the plant keeps holding the previous torque
                held = out.u
            q, dq = integrate.step(plant.model, data, q, dq, held, k * T, T, plant.disturbance)
        return itae(np.arange(N) * T, e), law.inertia.g
    J, g = run(True)
    g_own = run(False)[1]
    print(f'reported: g = {g:.4f}; own record: g = {g_own:.4f}')
    assert np.all(np.abs(J / _closed_form_itae() - 1) < 0.01)
    from pathlib import Path
    import re
    page = ' '.join((Path(__file__).resolve().parents[1] / 'docs' / 'user-guide.md')
                    .read_text().split())
    m = re.search(r'late at random, g ends at ([0-9.]+) on an exact model, ([0-9.]+) when the '
                  r'torque really held is reported', page)
    assert m, 'the user guide no longer prints the drift'
    assert (f'{g_own:.3f}', f'{g:.3f}') == m.groups()
    assert abs(g - 1.0) < abs(g_own - 1.0) / 3  # what reporting the applied torque buys


def _gap_run(reset: bool, T=1e-3, at=0.4, gap=27, timeout=25, after=10, estimate=True):
    """1 kHz discrete TVSL; at `at` no state reaches the controller for `gap` periods (a machine
    stall longer than smc_controller's state_timeout of `timeout` periods): the plant holds the
    last command, then the zero one published at the timeout. Then the states come back and the
    motion resumes; `reset`: as smc_controller does, TvslLaw.reset_observer() first;
    `estimate`: tvsl.inertia_estimate."""
    from tvsl_control.core.sim import integrate
    from tvsl_control.core.params.tables import build_law, build_plant

    sc = load_scenario('paper000').with_overrides(
        plant={'sample_time': T}, controller={'law': 'tvsl_discrete', 'sample_time': T,
                                              'tvsl.inertia_estimate': estimate})
    plant = build_plant(sc.plant)
    law = build_law(sc.controller, q_start=plant.q0)
    data = plant.model.create_data()
    q, dq, held = plant.q0.copy(), np.zeros(2), np.zeros(2)
    law.start(0.0, q, dq)
    k_gap = int(round(at / T))
    s, u = [], []
    for k in range(k_gap + gap + 1 + after):
        if k_gap < k <= k_gap + gap:  # no state answered
            if k - k_gap > timeout:
                held = np.zeros(2)
        else:
            if k == k_gap + gap + 1 and reset:
                law.reset_observer()
            out = law.step(k * T, q, dq, applied=held)
            held = out.u
            if k > k_gap:
                s.append(np.abs(out.s).max())
                u.append(np.abs(out.u).max())
        q, dq = integrate.step(plant.model, data, q, dq, held, k * T, T, plant.disturbance)
    return np.array(s), np.array(u)


def test_discrete_tvsl_resumes_cleanly_after_a_state_timeout():
    """A 27 ms stall at 1 kHz, beyond state_timeout (25 ms). With the observer's memory from
    before the gap, the estimate across it takes the zero torque of the last step for what was
    held over the whole gap, and the extrapolation carries that on: the states after the gap
    stay off the line (0.027 rad/s ten states later) and the torque wobbles (17 N m against ~9).
    Reset, the
    first step back is answered as a motion start and s returns to the line at the steering rate.
    The comparison is the observer's memory alone (the inertia estimate off); reset, the
    default (the estimate on, which keeps its g across the gap) returns as fast."""
    s_kept, u_kept = _gap_run(reset=False, estimate=False)
    s_fixed, u_fixed = _gap_run(reset=True, estimate=False)
    s_est, u_est = _gap_run(reset=True)
    print('after the gap, memory kept: |s|', s_kept.round(4), '|u|', u_kept.round(1))
    print('after the gap, reset:       |s|', s_fixed.round(4), '|u|', u_fixed.round(1))
    print('reset, inertia estimate:    |s|', s_est.round(4), '|u|', u_est.round(1))
    assert s_fixed[0] == s_kept[0]  # the gap's own excursion (zero torque for 2 ms): the same
    rho = math.exp(-auto_gains(0, 1e-3)[0] * 1e-3)
    for s, u in ((s_fixed, u_fixed), (s_est, u_est)):
        assert np.all(np.isfinite(u)) and np.max(u[1:]) < 15.0  # bounded, no wobble after the kick
        # back onto the line at the rate asked, s(k+1) = rho s(k), not worse than 10 % above it
        k = np.arange(1, s.size)
        assert np.all(s[1:] <= 1.1 * s[0] * rho ** k + 1e-4)
    assert np.max(s_kept[1:3]) > 0.02  # what the memory from before the gap did instead
    # docs/reliability.md's state-timeout row prints this run, at its digits
    from pathlib import Path
    import re
    row = ' '.join((Path(__file__).resolve().parents[1] / 'docs' / 'reliability.md')
                   .read_text().split())
    num = r'([0-9.]+(?:e-?[0-9]+)?)'
    m = re.search(re.escape('(in-process, NUM ms without states at 1 kHz, state_timeout NUM: '
                            "with the observer's memory kept, |s| is still NUM rad/s ten states "
                            'after the gap and the torque reaches NUM N m against ~NUM; with the '
                            "reset it is NUM rad/s there, falling at the law's steering rate)")
                  .replace('NUM', num), row)
    assert m, 'docs/reliability.md no longer prints the state-timeout run'
    gap, timeout, kept, peak, regular, reset = m.groups()
    assert (float(gap), float(timeout)) == (27, 25)  # _gap_run's defaults
    assert f'{s_kept[9]:.2g}' == kept and f'{max(u_kept[1:]):.0f}' == peak, (s_kept, u_kept)
    assert f'{u_kept[-1]:.0f}' == regular, u_kept
    assert f'{s_fixed[9]:.2g}' == f'{s_est[9]:.2g}' == reset, (s_fixed, s_est)


def test_reset_observer_restarts_the_estimate_not_the_motion():
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    from tvsl_control.core.params.tables import build_law
    q0 = np.array([3.9269908169872414, 1.4959965017094252])
    law = build_law(sc.controller, q_start=q0)
    law.start(0.0, q0, np.zeros(2))
    law.step(0.0, q0, np.zeros(2))
    law.step(0.002, q0 + 1e-6, np.array([-1e-3, -1e-3]), applied=[1.0, 2.0])
    designs, t0 = law.designs, law.t0
    law.reset_observer()
    assert law.designs == designs and law.t0 == t0
    # answered like the first step of a motion: no lumped-error term
    fresh = build_law(sc.controller, q_start=q0)
    fresh.start(0.0, q0, np.zeros(2))
    x = (0.5, q0 - 0.3, np.array([-1.0, -0.5]))
    np.testing.assert_array_equal(law.step(*x, applied=[5.0, 5.0]).u, fresh.step(*x).u)


@pytest.mark.parametrize('dq0', [[-0.2, -0.1], [-0.5, -0.3], [-0.9, -0.9]])
def test_new_target_while_moving_joins_the_designed_motion_through_the_state(dq0, tmp_path):
    """A motion started while the arm moves towards its target (0 < -de/e < c_f): the lines
    are those of the section-3 motion that passes through the state (core/design/moving_start.py), so
    s(0) = 0 exactly, |de| <= v_max and |dde| <= a_max hold from the start, and e decays along
    that motion (eq. 7/9 of the virtual start) with no rise."""
    from tvsl_control.core.sim.metrics import largest_rise, windowed_acceleration
    from tvsl_control.core.params.tables import build_plant
    from tvsl_control.core.sim.loop import simulate
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    q_d = np.array(sc.controller['target_positions'])
    e0 = np.array([1.0, 0.5])
    law = DiscreteTvslLaw(setup.model, q_d, v_max=2, a_max=4, c_f=[1, 2], sample_time=2e-3)
    r = simulate(setup.model, law, sample_time=2e-3, duration=4.0, q0=q_d + e0, dq0=dq0,
                 disturbance=setup.disturbance)
    assert np.all(law._shift > 0)  # both joints joined their motions at t_s > 0
    np.testing.assert_allclose(r.s[0], 0.0, atol=1e-12)
    for d, t_s, e, de in zip(law.designs, law._shift, e0, dq0):
        # the state is on the virtual motion at t_s: e = e0' exp(-A t_s^2/2), de = -A t_s e
        assert d.e0 * math.exp(-d.A * t_s ** 2 / 2) == pytest.approx(e, rel=1e-12)
        assert -d.A * t_s * e == pytest.approx(de, rel=1e-9)
    # the report judges the run against that same motion (A, t_f and the ITAE from the join,
    # not paper 000's from rest at e, which is 4-22 % off here): its eq. (12) is the run's
    # ITAE within 0.1 % (0.015 % from rest, README; margin for the observer's first steps)
    from tvsl_control.bag.from_run import write_run_bag
    from tvsl_control.report import Limits, report, summarize_bag
    write_run_bag(tmp_path / 'bag', r, ['joint1', 'joint2'])
    (summary,) = summarize_bag(tmp_path / 'bag')
    doc = report(summary, Limits(np.full(2, 2.0), np.full(2, 4.0), np.array([1.0, 2.0])))
    for j, d, t_s in zip(doc['joints'], law.designs, law._shift):
        assert (j['A'], j['t_f'], j['t_s']) == (d.A, d.t_f, t_s)
        assert j['itae'] / j['itae_closed_form'] == pytest.approx(1.0, abs=1e-3)
    ts, acc = windowed_acceleration(r.t, r.dq)
    assert np.all(np.max(np.abs(r.dq), axis=0) <= 2.0)
    # from 30 ms on, as for every start (before that the observer has not learnt d(t))
    assert np.all(np.max(np.abs(acc[ts >= 0.03]), axis=0) <= 4.0 * 1.01)
    assert np.all(largest_rise(r.q - r.q_d) <= 1e-5)


def test_a_state_moving_away_starts_from_rest_design_and_steers_back():
    """Moving away from the target no motion of section 3 passes through the state: the line
    starts as paper 000's at e (t_s = 0) and the discrete law steers s back at its rate."""
    from tvsl_control.core.design.moving_start import design_through
    d, t_s = design_through(1.0, 0.4, 2.0, 4.0, 1.0)
    assert t_s == 0.0 and d == dz.design_line(1.0, 2.0, 4.0, 1.0)
    d, t_s = design_through(1.0, -1.5, 2.0, 4.0, 1.0)  # faster than the final line c_f e
    assert t_s == 0.0
    # the closed loop of paper 000 (its d(t)) from such states: joint 1 moving away at
    # 0.4 rad/s, joint 2 towards at 1.5 rad/s, 1.5x its final line's c_f e. s(0) = de (c(0) = 0)
    # and s(k+1) = rho s(k), rho = exp(-steer_rate T) = 0.65 at the auto gains: measured
    # 0.647-0.659 over the first 5 steps (the observer's first samples), |s| < 8e-5 from 0.2 s
    from tvsl_control.core.params.tables import build_plant
    from tvsl_control.core.sim.loop import simulate
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    q_d = np.array(sc.controller['target_positions'])
    e0, dq0 = np.array([1.0, 0.5]), np.array([0.4, -1.5])
    law = DiscreteTvslLaw(setup.model, q_d, v_max=2, a_max=4, c_f=[1, 2], sample_time=2e-3)
    r = simulate(setup.model, law, sample_time=2e-3, duration=1.0, q0=q_d + e0, dq0=dq0,
                 disturbance=setup.disturbance)
    assert law._shift is None  # neither joint joined a motion: both lines start from rest
    assert law._rho == pytest.approx(0.65, abs=1e-12)
    np.testing.assert_allclose(r.s[0], dq0, rtol=1e-12)
    np.testing.assert_allclose(r.s[1:6] / r.s[:5], law._rho, atol=0.015)
    assert np.all(np.abs(r.s[r.t >= 0.2]) < 1e-4)


@pytest.mark.parametrize('delay', [0, 1])
def test_an_answer_that_overflows_once_is_not_the_laws_record(delay):
    """One state the law cannot answer finitely (dq = 1e200: the bias overflows), the caller
    holding its last safe command instead (smc_controller's rule), and the law told nothing of
    what was held (applied_effort: commands). Recording that NaN answer as held made the
    observer's every later sample NaN, and so every later answer: 250 of 250 steps after it.
    Now only that step's answer is non-finite, and the motion goes on as without it."""
    from tvsl_control.core.sim import integrate
    from tvsl_control.core.params.tables import build_law, build_plant

    sc = load_scenario('paper000').with_overrides(
        controller={'law': 'tvsl_discrete', 'command_delay': delay})
    setup = build_plant(sc.plant)
    law = build_law(sc.controller, q_start=setup.q0)
    T = setup.sample_time
    q, dq, safe = setup.q0.copy(), np.zeros(2), np.zeros(2)
    data = setup.model.create_data()
    law.start(0.0, q, dq)
    clean = build_law(sc.controller, q_start=setup.q0)
    clean.start(0.0, q, dq)
    qc, dqc, bad = q.copy(), dq.copy(), []
    for k in range(300):
        with np.errstate(all='ignore'):
            u = law.step(k * T, q, np.array([1e200, 0.0]) if k == 50 else dq).u
        if np.all(np.isfinite(u)):
            safe = u
        else:
            bad.append(k)
        q, dq = integrate.step(setup.model, data, q, dq, safe, k * T, T, setup.disturbance)
        uc = clean.step(k * T, qc, dqc).u
        qc, dqc = integrate.step(setup.model, data, qc, dqc, uc, k * T, T, setup.disturbance)
    assert bad == [50]
    # one period of the previous torque held, then a restarted observer: 0.5 s later the arm
    # is within 3e-5 rad (d = 0) and 1.3e-4 rad (d = 1) of the run without the overflow
    print('off the clean run by', np.abs(q - qc))
    assert np.all(np.abs(q - qc) < 5e-4), np.abs(q - qc)
