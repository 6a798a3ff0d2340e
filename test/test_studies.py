"""Studies (tvsl_control.studies, tvsl_study): tiny sample counts, numbers against closed forms
and physical expectations, output files, the process pool and a Dask cluster on loopback."""
import json
import math
import re

import numpy as np
import pytest

from tools import readme_tables
from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.control import fixed_line as fl
from tvsl_control.core.design.errors import DesignError
from tvsl_control.studies import (chattering, fixed_line, landscape, robustness, runner,
                                  sampling, study_module)
from tvsl_control.studies.common import StudyError, output_paths, write_outputs

E1, E2 = math.pi, math.pi / 3  # paper 000's e(0)


def _png_ok(path):
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20_000, path


def _written(module, out):
    for p in output_paths(module, out):
        assert p.is_file(), p
        if p.suffix == '.png':
            _png_ok(p)
    doc = json.loads((out / f'{module.NAME}.json').read_text())
    assert doc['study'] == module.NAME and doc['rows'] and 'series' not in doc
    header = (out / f'{module.NAME}.csv').read_text().splitlines()
    assert len(header) == len(doc['rows']) + 1
    return doc


# -- core/fixed_line: the rival's closed forms -------------------------------------------------

@pytest.mark.parametrize('reaching', fl.REACHING_LAWS)
@pytest.mark.parametrize('e0, c_f', [(E1, 1.0), (-E2, 2.0), (0.3, 1.0), (5.0, 0.5)])
def test_fixed_line_closed_forms_match_the_motion(reaching, e0, c_f):
    d = fl.design_fixed_line(e0, 2.0, 4.0, c_f, reaching)
    t = np.linspace(0.0, 40.0, 400_001)
    e, de, dde = fl.error_on_fixed_line(t, d)
    assert e[0] == pytest.approx(e0) and de[0] == 0.0
    # de and dde are the derivatives of e; no overshoot; |e| falls monotonically
    np.testing.assert_allclose(np.gradient(e, t)[5:-5], de[5:-5], atol=2e-3)
    assert np.all(np.sign(e[t < 20]) == np.sign(e0))
    assert np.all(np.diff(np.abs(e)) <= 1e-12)
    # on the line from t_r on, and the reaching ends there
    on = t >= d.t_r
    np.testing.assert_allclose((de + c_f * e)[on], 0.0, atol=1e-9)
    # the limits hold, and the peaks are what the design says
    assert np.max(np.abs(de)) <= d.peak_velocity * (1 + 1e-12)
    assert abs(fl.error_on_fixed_line(d.t_r, d)[1]) == pytest.approx(d.peak_velocity, rel=1e-12)
    assert d.peak_velocity <= 2.0 * (1 + 1e-9) and d.peak_acceleration <= 4.0 * (1 + 1e-9)
    assert np.max(np.abs(dde)) <= 4.0 * (1 + 1e-9)
    # the ITAE closed form against quadrature and a trapezoid of the curve
    assert d.itae == pytest.approx(fl.itae(d, 60.0), rel=1e-9)
    assert d.itae == pytest.approx(np.trapezoid(t * np.abs(e), t), rel=1e-5)


def test_constant_rate_k_is_the_largest_admissible_and_itae_falls_with_k():
    d = fl.design_fixed_line(E1, 2.0, 4.0, 1.0)  # velocity binds: k (1 - e^{-pi/k}) = 2
    assert d.binding == 'v' and d.k * -math.expm1(-math.pi / d.k) == pytest.approx(2.0)
    assert d.k == pytest.approx(3.195726, rel=1e-6)
    d2 = fl.design_fixed_line(E2, 2.0, 4.0, 2.0)  # acceleration binds
    assert d2.binding == 'a' and d2.k == 4.0
    ks = np.geomspace(0.05, 100.0, 60)
    J = [fl.design_fixed_line(E1, 2.0, 4.0, 1.0, k=k).itae for k in ks]
    assert np.all(np.diff(J) < 0)  # so the largest admissible k is the optimum
    assert J[-1] == pytest.approx(E1 / 1.0**2, rel=0.02)  # k -> inf: e0 exp(-c_f t)
    # the TVSL beats the conventional fixed line in closed form; the limit-saturated one wins
    for e0, c_f in ((E1, 1.0), (E2, 2.0)):
        j_tvsl = dz.design_line(e0, 2.0, 4.0, c_f).itae
        assert fl.design_fixed_line(e0, 2.0, 4.0, c_f).itae > j_tvsl
        assert fl.design_fixed_line(e0, 2.0, 4.0, c_f, 'saturated').itae < j_tvsl
    with pytest.raises(DesignError):
        fl.design_fixed_line(1.0, 2.0, math.inf, 1.0)
    with pytest.raises(DesignError):
        fl.design_fixed_line(0.0, 2.0, 4.0, 1.0)


# -- runner ------------------------------------------------------------------------------------

def test_run_many_keeps_order_and_matches_serial():
    tasks = [dict(law='dlsmc', delta=d, duration=0.6) for d in (0.3, 0.0, 0.01, 0.001)]
    serial = runner.run_many(chattering.run_one, tasks, workers=1)
    pooled = runner.run_many(chattering.run_one, tasks, workers=2)
    assert [r['delta'] for r in pooled] == [0.3, 0.0, 0.01, 0.001]
    for a, b in zip(serial, pooled):
        np.testing.assert_array_equal(a['chattering_rate'], b['chattering_rate'])
        np.testing.assert_array_equal(a['rms_error'], b['rms_error'])
    # with another thread alive the pool spawns its workers (a fork would copy held locks)
    import threading
    stop = threading.Event()
    th = threading.Thread(target=stop.wait, daemon=True)
    th.start()
    try:
        assert runner._start_method() == 'spawn'
        spawned = runner.run_many(chattering.run_one, tasks[:2], workers=2)
    finally:
        stop.set()
        th.join()
    for a, b in zip(serial, spawned):
        np.testing.assert_array_equal(a['chattering_rate'], b['chattering_rate'])
    assert runner.run_many(chattering.run_one, []) == []
    assert runner.default_workers() >= 1
    assert runner.sample_seeds(7, 4) == runner.sample_seeds(7, 4)
    assert len(set(runner.sample_seeds(7, 100))) == 100


# -- the five studies ----------------------------------------------------------------------------

def test_sampling_band_grows_like_eq17_and_the_qsm_is_lost_past_the_papers_range(tmp_path):
    # the run the README's sampling findings print (readme_tables: the study on the T grid cut
    # to paper 001's T and the brackets of its crossings), computed once for both tests
    res = readme_tables.sampling_study()
    for law in sampling.LAWS:
        f = res['findings'][law]
        # in the paper's range the QSM holds and |s| stays near the band of eq. (17)
        assert not f['lost_within_paper_range']
        for Tp in ('0.002', '0.004', '0.04'):
            ratio = np.asarray(f['at_paper_T'][Tp]['s_over_band17'])
            assert np.all((ratio > 0.4) & (ratio < 2.0)), (law, Tp, ratio)
            assert np.all(np.asarray(f['at_paper_T'][Tp]['rho']) < 1.0)
        # |s| grows with T as the band of eq. (17) does (which is ~ T): 2 -> 4 -> 40 ms
        s2, s4, s40 = (np.asarray(f['at_paper_T'][k]['max_abs_s']) for k in ('0.002', '0.004',
                                                                             '0.04'))
        b2, b40 = (np.asarray(f['at_paper_T'][k]['band_eq17']) for k in ('0.002', '0.04'))
        assert np.all((s2 < s4) & (s4 < s40))
        assert np.all((b40 / b2 > 15) & (b40 / b2 < 30))  # ~ T (20x), eps_max grows a little
        assert np.all(s40 / s2 > 4)
        # ... and the sweep's end (160 ms) has lost it
        assert f['T_lost'] is not None and 0.04 < f['T_lost'] <= sampling.T_MAX
        assert f['T_held'] < f['T_lost']
        # eq. (34): T_max for the required band is where the eq.-34 band reaches it
        assert 0.002 < f['t_max_eq34'] < 0.04
    rows = [r for r in res['rows'] if r['T'] == 0.004]
    for r in rows:  # eq. (17) itself
        assert r['band_eq17'] == pytest.approx(r['eps_max'] * 0.004 / (1 - 2.0 * 0.004))
    write_outputs(sampling, res, tmp_path)
    doc = _written(sampling, tmp_path)
    assert doc['settings']['loss_criterion'].startswith('rms(r)/rms(T eps) >= 1')
    with pytest.raises(StudyError, match='--overwrite'):
        write_outputs(sampling, res, tmp_path)


def test_fixed_line_tvsl_beats_the_conventional_fixed_line_with_equal_limits(tmp_path):
    res = fixed_line.run(samples=2, workers=2, duration=6.0)
    f = res['findings']['paper_example']
    tv, cr, sat = f['tvsl_discrete'], f['fixed_constant_rate'], f['fixed_saturated']
    # every closed loop lies on its closed form (ITAE to the same 6 s horizon)
    for law in ('tvsl_discrete', 'fixed_constant_rate', 'fixed_saturated'):
        np.testing.assert_allclose(f[law]['itae'], f[law]['itae_closed_form'], rtol=0.01)
    # the same limits: |de| <= v_max everywhere; the TVSL and the saturated line meet a_max
    for x in (tv, cr, sat):
        assert np.all(np.asarray(x['velocity_ratio']) <= 1.01)
    assert np.all(np.asarray(tv['acceleration_ratio']) <= 1.02)
    # paper 000's claim against the conventional (constant-rate) fixed line: no reaching phase,
    # lower ITAE on both joints
    assert np.all(np.asarray(tv['itae']) < np.asarray(cr['itae']))
    assert np.all(np.asarray(tv['time_off_line']) == 0.0)
    assert np.all(np.asarray(cr['time_off_line']) > 0.3)
    # ... but reaching as fast as the limits allow beats the TVSL (the finding the study reports)
    assert np.all(np.asarray(sat['itae']) < np.asarray(tv['itae']))
    write_outputs(fixed_line, res, tmp_path)
    _written(fixed_line, tmp_path)


def _docs_words():
    return ' '.join(readme_tables.docs_text().split())


def _at(x, printed):
    """`x` prints as `printed` at its printed decimals."""
    dec = len(printed.split('.')[1]) if '.' in printed else 0
    return f'{x:.{dec}f}' == f'{float(printed):.{dec}f}'


LANDSCAPE = (r"- \*\*landscape\*\* \(rerun with today's defaults, the inertia estimate on, "
             r"`tvsl_study landscape`, (\d+) A values per joint from (\S+) to (\S+) A_opt\): "
             r"J\(A\) of eq\. \(12\) with the limit boundaries; the discrete law's closed-loop "
             r"points lie on it within (\S+) % \(the largest at (\S+) A_opt; (\S+) % / (\S+) % "
             r"at A_opt\),.*? law \(5\) sampled at 2 ms lies up to (\d+) % off it \(at \S+ A_opt; "
             r"joint 2 \+(\d+) % at A_opt;")
TORQUE_BOUNDARY = (r"the planar URDF's (\d+) N m binds only beyond (\d+) A_opt, so the study uses "
                   r"(\d+) / (\d+) N m: A_tau = (\S+) A_opt, binding on joint (\d)")


def test_landscape_closed_loop_points_lie_on_eq12(tmp_path):
    # A = 0.1, 1, 10 x A_opt, the study's 10 s horizon: the ends and the optimum of the docs'
    # 9-point grid, where its largest deviations lie (both laws: at 10 A_opt)
    res = landscape.run(samples=2, workers=2)
    lim = res['findings']['limits']
    assert lim[0]['A_opt'] == pytest.approx(1.1072, abs=1e-4)  # paper 000's values
    assert lim[1]['A_opt'] == pytest.approx(3.8197, abs=1e-4)
    for L in lim:
        assert L['A_opt'] == pytest.approx(min(L['A_v'], L['A_a']))
        # A_v is where the closed-form peak velocity reaches v_max (when it binds)
        if L['A_v'] < L['A_a']:
            assert dz.peak_velocity(L['A_v'], L['e0'], L['c_f']) == pytest.approx(L['v_max'])
    disc = [r for r in res['rows'] if r['law'] == 'tvsl_discrete']
    assert len(disc) == 6
    for r in disc:
        assert r['ratio'] == pytest.approx(1.0, abs=0.01), r
    assert res['findings']['tvsl_discrete']['limits_met_iff_feasible']
    # torque boundary: both joints at the common multiple k_tau of A_opt, where the designed
    # motion's peak torque (closed form, RNEA) meets a limit; the closed loop agrees: the
    # discrete law's measured torque stays within the limits below k_tau (0.1, 1 x A_opt) and
    # exceeds the binding joint's beyond it (10 x A_opt)
    tb = res['findings']['torque_boundary']
    k_tau, b = tb['multiple'], tb['binding_joint'] - 1
    assert 1.0 < k_tau < 10.0
    for j, (L, cv) in enumerate(zip(lim, res['series']['curves'])):
        assert L['A_tau'] == pytest.approx(k_tau * L['A_opt'], rel=1e-12)
        inside = np.asarray(cv['A_torque']) <= L['A_tau']
        assert np.all(np.asarray(cv['peak_torque'])[inside] <= L['effort_limit'] * (1 + 1e-9))
    cb = res['series']['curves'][b]
    over = np.asarray(cb['peak_torque'])[np.asarray(cb['A_torque']) > lim[b]['A_tau']]
    assert over[0] > lim[b]['effort_limit']
    for r in disc:
        assert (r['torque_ratio'] < 1.0) == (r['A_multiple'] < k_tau) or r['joint'] != b + 1, r
    # the docs' figures at their printed digits
    words = _docs_words()
    n, lo, hi, dev, where, opt1, opt2, law5, law5_opt2 = re.search(LANDSCAPE, words).groups()
    assert int(n) == landscape.DEFAULT_SAMPLES
    assert (float(lo), float(hi)) == landscape.MULTIPLE_RANGE
    assert res['settings']['duration'] == landscape.DURATION
    worst = max(disc, key=lambda r: abs(r['ratio'] - 1))
    assert _at(100 * abs(worst['ratio'] - 1), dev) and _at(worst['A_multiple'], where)
    at_opt = [r for r in disc if r['A_multiple'] == 1.0]
    assert _at(100 * (at_opt[0]['ratio'] - 1), opt1) and _at(100 * (at_opt[1]['ratio'] - 1), opt2)
    rows5 = [r for r in res['rows'] if r['law'] == 'tvsl']
    assert _at(100 * max(abs(r['ratio'] - 1) for r in rows5), law5)
    assert max(rows5, key=lambda r: abs(r['ratio'] - 1))['A_multiple'] == float(where)
    (j2,) = [r for r in rows5 if r['A_multiple'] == 1.0 and r['joint'] == 2]
    assert _at(100 * (j2['ratio'] - 1), law5_opt2)
    urdf, beyond, lim1, lim2, k_printed, joint = re.search(TORQUE_BOUNDARY, _docs_words()).groups()
    assert landscape.EFFORT_LIMITS == (float(lim1), float(lim2))
    assert _at(k_tau, k_printed) and tb['binding_joint'] == int(joint)
    q_d = np.asarray(landscape.scenario('paper000').controller['target_positions'], float)
    # the URDF's limit: no binding joint up to the search's end, 20 A_opt
    loose = landscape.torque_boundary([dict(L) for L in lim], q_d, (float(urdf),) * 2)
    assert loose['binding_joint'] is None and loose['multiple'] == float(beyond)
    write_outputs(landscape, res, tmp_path)
    _written(landscape, tmp_path)


def test_robustness_common_draws_and_physical_expectations(tmp_path):
    res = robustness.run(samples=3, workers=2, laws=('dlsmc', 'tvsl_discrete'))
    rows = res['rows']
    fac = lambda law: [(r['sample'], r['factor_inertia']) for r in rows
                       if r['law'] == law and r['joint'] == 1]
    assert fac('dlsmc') == fac('tvsl_discrete')  # the same draws for every law
    np.testing.assert_array_equal(robustness.draws(3), robustness.draws(3))
    for r in rows:
        if r['law'] == 'tvsl_discrete' and r['finite']:
            assert r['itae_ratio'] == pytest.approx(1.0, abs=0.01)  # on eq. (12) under errors
    assert res['findings']['dlsmc']['diverged'] == 0
    # the docs' bullet: the draws per law, and the largest D^/D they reach (robustness.overrides)
    n, top = re.search(r'`tvsl_study robustness`, (\d+) draws per law, the same for every law\): '
                       r'.*? The draws reach D\^/D = (\S+);', _docs_words()).groups()
    assert int(n) == robustness.DEFAULT_SAMPLES
    u = robustness.draws(int(n))
    np.testing.assert_array_equal(u[:3], robustness.draws(3))  # the 3 draws run here are its first
    assert _at(max(robustness.overrides('paper000', x)[2]['inertia'] for x in u), top)
    write_outputs(robustness, res, tmp_path)
    _written(robustness, tmp_path)


def test_discrete_tvsl_survives_an_inertia_overestimated_by_20_percent():
    """The deadbeat law of before diverged at D^ = 1.2 D (its region ended at 1.143:
    core/design/stability.py; the fixed-gain loop's at no delay ends at 2.06); the defaults (the
    inertia estimate on) at the robustness study's worst corner (D^ = 1.2 D with its other
    errors) stay on eq. (12)."""
    u = [0.5, 0.25, 0.25, 0.375, 1 / 3, 0.0, 0.0]  # D^ 1.0 (u0 = 0.5), paper-like others
    ok = robustness.run_one('tvsl_discrete', u)
    assert ok['finite'] and np.allclose(ok['itae_ratio'], 1.0, atol=0.01)
    high = robustness.run_one('tvsl_discrete', [1.0] + u[1:])  # D^ = 1.2 D
    assert high['finite'] and np.allclose(high['itae_ratio'], 1.0, atol=0.01)


CHATTERING = (r"- \*\*chattering\*\* \(eq\. 47; rerun, `tvsl_study chattering`, (\d+) widths "
              r"from 0 to (\S+) rad/s\): a boundary layer of (\S+) rad/s \(DLSMC\) / (\S+) rad/s "
              r"\(DTSMC\) "
              r"cuts the chattering index tenfold; the rms error then changes by x (\S+) / (\S+) / "
              r"(\S+) \(DLSMC: joint 2 pays\) and x (\S+) / (\S+) / (\S+) \(DTSMC\); a (\S+) rad/s "
              r"layer costs up to (\d+)x \(DLSMC\) and (\d+)x \(DTSMC\) in error")


def test_chattering_falls_with_the_boundary_layer_and_costs_accuracy(tmp_path):
    """The study's 10 s runs, per law at the widths of its 10-point grid the docs' bullet names
    (the sign law, the width that cuts the chattering tenfold, 1 rad/s); every figure of the
    bullet at its printed digits."""
    m = re.search(CHATTERING, _docs_words())
    assert m, 'the chattering bullet no longer reads as the test expects'
    g = m.groups()
    n, top = int(g[0]), float(g[1])
    grid = chattering.deltas(n).tolist()
    assert n == chattering.DEFAULT_SAMPLES and grid[0] == 0.0 and grid[-1] == top == float(g[10])
    printed = {'dlsmc': (float(g[2]), g[4:7], g[11]), 'dtsmc': (float(g[3]), g[7:10], g[12])}
    cuts = sorted(c for c, _, _ in printed.values())
    assert set(cuts) <= set(grid)
    res = chattering.run(workers=2, widths=[0.0, *cuts, top])  # one pool for the 8 runs
    assert res['settings']['duration'] == chattering.DURATION
    for law, (cut, change, cost) in printed.items():
        f = res['findings'][law]
        pts = sorted((r for r in res['rows'] if r['law'] == law and r['joint'] == 2),
                     key=lambda r: r['delta'])
        tv = [r['chattering_rate'] for r in pts]
        assert all(a > b for a, b in zip(tv, tv[1:])) and tv[-1] < 1e-2 * tv[0]
        # every joint 10x less at `cut`; DLSMC's 0.0056 is the grid point before DTSMC's 0.013
        assert f['first_delta_10x_less_chattering']['delta'] == cut, f
        assert all(_at(x, p) for x, p in zip(f['first_delta_10x_less_chattering']['error_vs_sign'],
                                              change)), (law, f, change)
        wide = f['per_delta'][-1]
        assert wide['delta'] == top and _at(np.max(wide['error_vs_sign']), cost), (law, wide)
    write_outputs(chattering, res, tmp_path)
    _written(chattering, tmp_path)


# -- command line and Dask -----------------------------------------------------------------------

def test_cli_writes_and_refuses_to_overwrite(tmp_path, capsys):
    from tvsl_control.cli import tvsl_study
    out = tmp_path / 'o'
    assert tvsl_study.main(['chattering', '--out', str(out), '--samples', '2',
                            '--workers', '1']) == 0
    _written(chattering, out)
    assert 'chattering:' in capsys.readouterr().out
    before = (out / 'chattering.json').read_bytes()
    assert tvsl_study.main(['chattering', '--out', str(out)]) == 2
    assert '--overwrite' in capsys.readouterr().err
    assert (out / 'chattering.json').read_bytes() == before
    # `all` checks every study's outputs before running any
    assert tvsl_study.main(['all', '--out', str(out), '--samples', '1']) == 2
    assert not (out / 'sampling.json').exists()
    with pytest.raises(SystemExit):
        tvsl_study.main(['nope'])
    with pytest.raises(KeyError):
        study_module('nope')


def _listening(proc):
    """(ip, port) of every listening inet socket of psutil process `proc` and its children."""
    import psutil
    out = []
    for p in [proc] + proc.children(recursive=True):
        try:
            conns = p.net_connections(kind='inet')
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        out += [c.laddr for c in conns if c.status == psutil.CONN_LISTEN]
    return out


def test_dask_local_cluster_on_loopback_gives_the_local_numbers():
    import distributed   # pinned (requirements.txt, psutil with it): missing is a failure
    import psutil
    local = chattering.run(samples=2, workers=1, duration=1.0)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address='127.0.0.1:0',
                                  worker_dashboard_address='127.0.0.1:0') as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith('tcp://127.0.0.1:')
        socks = _listening(psutil.Process())
        assert socks and all(ip == '127.0.0.1' for ip, _ in socks), socks
        remote = chattering.run(samples=2, scheduler=addr, duration=1.0)
    assert remote['rows'] == local['rows']
    assert json.dumps(remote['findings'], default=str) == json.dumps(local['findings'],
                                                                     default=str)
