"""Paper 000 section 3 design and paper 001's band / T_max, against the papers and closed forms."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad

from tvsl_control.core.design import dsmc_band
from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.design.errors import DesignError


def test_paper000_example_values():
    # Section 4: A_opt ~ 1.1072, 3.8197 1/s^2; t_f ~ 0.9032, 0.5236 s (4 digits as printed).
    d1, d2 = dz.design_lines([math.pi, math.pi / 3], 2.0, 4.0, [1.0, 2.0])
    assert round(d1.A, 4) == 1.1072 and round(d2.A, 4) == 3.8197
    assert round(d1.t_f, 4) == 0.9032 and round(d2.t_f, 4) == 0.5236
    assert (d1.branch, d2.branch) == ('v3', 'a')  # NOTES.md: joint 1 eq. 22 v3, joint 2 eq. 21


def test_itae_closed_form_matches_quadrature_of_the_motion():
    # eq. (12) is the integral of t|e| over the motion (7)/(9); integrate that motion numerically.
    for A, e0, cf in [(1.1072, math.pi, 1.0), (3.8197, 1.0, 2.0), (0.3, -2.0, 1.5), (50.0, 0.2, 1.0)]:
        tf = cf / A
        f = lambda t: t * abs(dz.error_on_line(t, A, e0, cf)[0])
        num = quad(f, 0, tf, epsabs=1e-13)[0] + quad(f, tf, np.inf, epsabs=1e-13)[0]
        assert dz.itae(A, e0, cf) == pytest.approx(num, rel=1e-9)
        # truncated horizon too
        H = 1.7 * tf + 0.5
        num_h = quad(f, 0, min(tf, H), epsabs=1e-13)[0] + (quad(f, tf, H, epsabs=1e-13)[0] if H > tf else 0)
        assert dz.itae(A, e0, cf, horizon=H) == pytest.approx(num_h, rel=1e-9)
        # eq. (12) as printed
        printed = abs(e0) / A * (1 + A / cf**2 * math.exp(-cf**2 / (2 * A)))
        assert dz.itae(A, e0, cf) == pytest.approx(printed, rel=1e-12)


def test_error_on_line_solves_the_line_equation():
    # de = -c(t) e on the line, and dde is the derivative of de (finite differences).
    A, e0, cf = 2.0, 1.3, 1.8
    t = np.linspace(0, 3, 30001)
    e, de, dde = dz.error_on_line(t, A, e0, cf)
    c = np.where(t < cf / A, A * t, cf)
    np.testing.assert_allclose(de, -c * e, atol=1e-14)
    mid = (t[1:-1] < cf / A - 1e-3) | (t[1:-1] > cf / A + 1e-3)
    fd = (de[2:] - de[:-2]) / (t[2:] - t[:-2])
    np.testing.assert_allclose(fd[mid], dde[1:-1][mid], atol=1e-6)


@pytest.mark.parametrize('A', [0.2, 1.0, 3.24, 3.25, 10.0, 400.0])
def test_peak_formulas_match_dense_sampling(A):
    e0, cf = -1.4, 1.8
    t = np.linspace(0, 20, 400001)
    _, de, dde = dz.error_on_line(t, A, e0, cf)
    assert dz.peak_velocity(A, e0, cf) == pytest.approx(np.max(np.abs(de)), rel=1e-6)
    assert dz.peak_acceleration(A, e0, cf) == pytest.approx(np.max(np.abs(dde)), rel=1e-9)


def test_itae_falls_as_A_grows():
    A = np.geomspace(1e-2, 1e3, 400)
    J = np.array([dz.itae(a, 1.0, 1.3) for a in A])
    assert np.all(np.diff(J) < 0)
    assert dz.itae(math.inf, 1.0, 1.3) == pytest.approx(1.0 / 1.3**2)


def _largest_feasible_A(e0, v, a, cf):
    """Independent answer: bisection on the closed-form peaks (both increase with A)."""
    ok = lambda A: dz.peak_velocity(A, e0, cf) <= v * (1 + 1e-13) and A * abs(e0) <= a * (1 + 1e-13)
    if math.isinf(a) and ok(1e300):
        return math.inf
    lo, hi = 1e-12, a / abs(e0) if math.isfinite(a) else 1e12
    if ok(hi):
        return hi
    for _ in range(300):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def test_piecewise_formulas_equal_the_constrained_optimum_on_a_grid():
    seen = set()
    for cf in (0.3, 1.0, 2.0, 5.0):
        for v in (0.5, 2.0):
            for a in (1.0, 4.0, 20.0, math.inf):
                for e0 in np.geomspace(0.01, 20, 60):
                    d = dz.design_line(e0, v, a, cf)
                    seen.add(d.branch)
                    ref = _largest_feasible_A(e0, v, a, cf)
                    if math.isinf(ref):
                        assert math.isinf(d.A)
                    else:
                        assert d.A == pytest.approx(ref, rel=1e-9), (e0, v, a, cf, d)
                    assert dz.peak_velocity(d.A, e0, cf) <= v * (1 + 1e-9)
                    assert dz.peak_acceleration(d.A, e0, cf) <= a * (1 + 1e-9) or math.isinf(a)
    assert seen == {'a', 'v1', 'v2', 'v3'}


def test_every_branch_of_section_3_is_reachable():
    v, a = 2.0, 4.0
    # eq. (21): c_f >= a / (sqrt(e) v) -> 'a' below e v^2 / a, 'v1' above
    cf = 2.0
    assert dz.design_line(0.9 * math.e * v**2 / a, v, a, cf).branch == 'a'
    assert dz.design_line(1.1 * math.e * v**2 / a, v, a, cf).branch == 'v1'
    # eq. (22): c_f < a / (sqrt(e) v) -> 'a' | 'v3' | 'v1' split at e^B and sqrt(e) v / c_f
    cf = 1.0
    eB = dz.boundary_error(v, a, cf)
    assert v / cf < eB < math.sqrt(math.e) * v / cf
    assert dz._a_acc(eB, a) == pytest.approx(dz._a_v3(eB, v, cf), rel=1e-12)
    assert dz.design_line(0.99 * eB, v, a, cf).branch == 'a'
    assert dz.design_line(1.01 * eB, v, a, cf).branch == 'v3'
    assert dz.design_line(1.01 * math.sqrt(math.e) * v / cf, v, a, cf).branch == 'v1'
    # section 3.1 alone: |e0| <= v / c_f -> A -> infinity, J = |e0| / c_f^2
    d = dz.design_line(0.5 * v / cf, v, math.inf, cf)
    assert d.branch == 'v2' and math.isinf(d.A) and d.itae == pytest.approx(0.5 * v / cf / cf**2)
    # section 3.2 alone
    d = dz.design_line(1.5, math.inf, a, cf)
    assert d.branch == 'a' and d.A == pytest.approx(a / 1.5)


@pytest.mark.parametrize('kwargs, rule', [
    (dict(e0=0.0, v_max=2, a_max=4, c_f=1), 'nonzero initial error'),
    (dict(e0=1.0, v_max=-2, a_max=4, c_f=1), 'velocity limit must be positive'),
    (dict(e0=1.0, v_max=2, a_max=0, c_f=1), 'acceleration limit must be positive'),
    (dict(e0=1.0, v_max=2, a_max=4, c_f=0), 'final slope must be positive'),
    (dict(e0=1.0, v_max=math.inf, a_max=math.inf, c_f=1), 'both infinite'),
])
def test_invalid_designs_name_the_rule(kwargs, rule):
    with pytest.raises(DesignError, match=rule) as info:
        dz.design_line(**kwargs)
    assert isinstance(info.value, ValueError)


def test_paper001_band_and_sample_time_bound():
    eps, h, T = np.array([5.0, 6.0, 5.0]), np.array([2.0, 2.0, 2.0]), 0.002
    band = dsmc_band.quasi_sliding_band(eps, h, T)
    np.testing.assert_allclose(band, eps * T / (1 - h * T))  # eq. (17)
    # The band is the fixed point of Gao's law (15) for |s| reached from above: iterate it.
    s = np.array([1.0, -2.0, 0.5])
    for _ in range(5000):
        s = (1 - h * T) * s - T * eps * np.sign(s)
    assert np.all(np.abs(s) <= band * (1 + 1e-12))
    tmax = dsmc_band.sample_time_bound([0.05, 0.05, 0.05], eps + 0.1, h, [5, 6, 5])
    assert tmax == pytest.approx(min(2 * 0.05 / (e + 0.1 + 2 * 0.05 + d) for e, d in zip(eps, [5, 6, 5])))
    with pytest.raises(DesignError, match=r'1 - h T .* <= 0'):
        dsmc_band.check_reaching_law([2.0, 600.0], 0.002)
    with pytest.raises(DesignError, match='must be positive'):
        dsmc_band.check_reaching_law([2.0, -1.0], 0.002)


@pytest.mark.parametrize('p, ok', [(0.6, True), (3 / 7, True), (1 / 3, True), (0.5, False),
                                   (2 / 3, False), (1.0, False), (1.2, False), (0.0, False),
                                   (0.123456, False)])
def test_terminal_power_must_be_odd_over_odd(p, ok):
    if ok:
        p1, p2 = dsmc_band.check_fractional_power(p)
        assert p1 % 2 == 1 and p2 % 2 == 1 and p1 < p2
    else:
        with pytest.raises(DesignError, match=r'eq\. 38'):
            dsmc_band.check_fractional_power(p)


def test_tvsl_design_cli_json():
    out = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.tvsl_design', '--e0',
                          f'{math.pi},{math.pi / 3}', '--v-max', '2', '--a-max', '4', '--c-f', '1,2',
                          '--json'], capture_output=True, text=True, check=True).stdout
    joints = json.loads(out)['joints']
    assert [round(j['A'], 4) for j in joints] == [1.1072, 3.8197]
    assert [round(j['t_f'], 4) for j in joints] == [0.9032, 0.5236]
    assert [j['branch'] for j in joints] == ['v3', 'a']
    assert joints[0]['itae'] == pytest.approx(dz.itae(joints[0]['A'], math.pi, 1.0))
    bad = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.tvsl_design', '--e0', '1',
                          '--v-max', '-1', '--a-max', '4', '--c-f', '1'], capture_output=True, text=True)
    assert bad.returncode == 2 and 'velocity limit must be positive' in bad.stderr
    assert 'Traceback' not in bad.stderr


def test_boundary_error_bisection_is_brents_root_to_the_last_bits():
    """e^B of eq. (22) by the package's bisection (no scipy import in the nodes) against
    scipy's Brent method at its tightest tolerance, over eq. (22)'s whole domain of c_f: the
    same root within 4 eps relative, and A^a = A^v3 there."""
    from scipy.optimize import brentq
    rng = np.random.default_rng(5)
    for _ in range(300):
        v, a = 10.0 ** rng.uniform(-2, 2, size=2)
        cf = rng.uniform(0.01, 0.999) * a / (math.sqrt(math.e) * v)  # eq. (22): c_f below
        eB = dz.boundary_error(v, a, cf)
        f = lambda e: dz._a_acc(e, a) - dz._a_v3(e, v, cf)
        lo = v / cf * (1.0 + 1e-12) + 1e-12 * v / cf
        ref = brentq(f, lo, math.sqrt(math.e) * v / cf, xtol=1e-300,
                     rtol=4 * np.finfo(float).eps, maxiter=500)
        assert abs(eB - ref) <= 4 * np.finfo(float).eps * ref, (v, a, cf, eB, ref)
    with pytest.raises(DesignError, match='no sign change'):
        dz.boundary_error(1.0, 1.0, 1.0)  # c_f above a / (sqrt(e) v): eq. (21), no e^B


def test_tvsl_design_model_without_any_limit_says_why_a_is_infinite():
    """planar_2dof's URDF has no velocity limit: with no --v-max/--a-max the lines start at
    their final slope (A = inf, an unbounded torque at t = 0), and the tool says so; with
    --a-max the rates are finite and nothing is said."""
    cmd = [sys.executable, '-m', 'tvsl_control.cli.tvsl_design', '--model', 'planar_2dof',
           '--q0', '1,1', '--target', '0,0', '--c-f', '1,2']
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and ' inf ' in out.stdout, out.stdout
    assert out.stderr.count('A = inf') == 2 and 'give --a-max' in out.stderr, out.stderr
    out = subprocess.run(cmd + ['--a-max', '4'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'A = inf' not in out.stderr, out.stderr


@pytest.mark.parametrize('A, e0, c_f', [(1.1072, 3.0, 1.0), (3.8197, -1.0, 2.0), (0.3, 0.5, 3.0),
                                        (math.inf, 1.2, 2.0), (50.0, 0.1, 1.0)])
def test_itae_of_a_joined_motion_is_the_integral_from_the_join(A, e0, c_f):
    """itae_joined = int_0^H t |e(t + t_s)| dt of the motion on the line (eqs. 7-9), against
    adaptive quadrature (relative 1e-13 asked; the two agreed within 7e-11 on this grid when
    it was written), joins at 0 (eq. 12 itself, `itae`), before, at and after t_f, finite and
    infinite horizons."""
    from scipy.integrate import quad
    t_f = 0.0 if math.isinf(A) else c_f / A
    for t_s in (0.0, 1e-9, 0.3 * t_f, 0.99 * t_f, t_f, 1.5 * t_f + 0.1):
        for H in (0.05, 0.7, 6.0, math.inf):
            f = lambda t: t * abs(float(dz.error_on_line(t + t_s, A, e0, c_f)[0]))
            upper = H if math.isfinite(H) else 400.0 + 60.0 / c_f
            kink = [p for p in (t_f - t_s,) if 0.0 < p < upper]
            want = quad(f, 0.0, upper, points=kink or None, limit=500, epsabs=0.0,
                        epsrel=1e-13)[0]
            assert dz.itae_joined(A, e0, c_f, t_s, H) == pytest.approx(want, rel=1e-9)


def test_the_docs_infinite_horizon_itae_of_paper_000():
    """docs/results.md: '`tvsl_design` and the controller's log give J over an infinite horizon
    (4.8374 and 0.4292 rad s^2)': eq. (12) without a horizon for paper 000's example (its
    scenario's e(0) and limits), at the printed digits, and the same as the design's own J."""
    import re
    from tools import readme_tables
    from tvsl_control.core.sim.scenario import load_scenario
    words = ' '.join(readme_tables.docs_text().split())
    m = re.search(r"give J over an infinite horizon \(([0-9.]+) and ([0-9.]+) rad s\^2\)", words)
    assert m, 'the docs no longer give the infinite-horizon J'
    sc = load_scenario('paper000')
    e0 = np.asarray(sc.plant['initial_positions']) - np.asarray(sc.controller['target_positions'])
    lines = dz.design_lines(e0, sc.controller['tvsl.v_max'], sc.controller['tvsl.a_max'],
                            sc.controller['tvsl.c_f'])
    J = [dz.itae(d.A, d.e0, d.c_f) for d in lines]
    assert J == [d.itae for d in lines]
    assert tuple(f'{j:.4f}' for j in J) == m.groups(), J
