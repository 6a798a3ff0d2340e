"""Torque-feasible TVSL design (core/design/torque.py) on a real arm's URDF (UR5 of
example-robot-data 6.0.0: six revolute joints, URDF effort limits 150, 150, 150, 28, 28, 28 N m).

Closed forms: the designed torque is pin.rnea on the trajectory of eqs. (7)-(10) written out
here; the feasible rate is the largest (a slightly larger one breaks the limit); a loose limit
gives paper 000's design. Closed loop: the discrete TVSL in process (core.sim.loop.simulate, effort
limits on the plant) with and without the torque constraint, and once through DDS.
"""
from __future__ import annotations

import importlib.metadata
import json
import math
import re
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
import yaml

from tvsl_control.core.design import tvsl_lines as dz
from tvsl_control.core.design import torque as td
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.dynamics.model import ModelScale
from tvsl_control.core.sim.loop import simulate
from tvsl_control.core.control.tvsl_discrete import DiscreteTvslLaw

from conftest import REPO
from tools import readme_tables
from test_nodes import by_stamp, finish, probe, start_lockstep_pair  # noqa: F401 (fixture)


def ur5_path() -> str:
    """The UR5 URDF of the installed example-robot-data (located through its distribution)."""
    dist = importlib.metadata.distribution('example-robot-data')
    return str(dist.locate_file('cmeel.prefix/share/example-robot-data/robots/ur_description/'
                                'urdf/ur5_robot.urdf'))


UR5 = load_model(ur5_path())
LIMITS = np.array(UR5.effort_limits)  # the URDF's <limit effort>
# A demanding motion: every joint moves 1.2-1.5 rad, a_max = 60 rad/s^2 (paper 000's lines then
# ask the shoulder lift for ~230 N m at t = 0 against its 150 N m), the URDF's velocity limits.
Q_D = np.array([0.0, -1.0, 1.0, -1.5, 0.0, 0.0])
E0 = np.array([1.5, 1.2, -1.5, 1.2, 1.2, 1.2])
Q0 = Q_D + E0
A_MAX, C_F, T = 60.0, 3.0, 0.002


def _lines(e0=E0, a_max=A_MAX, c_f=C_F):
    return dz.design_lines(e0, UR5.velocity_limits, a_max, c_f)


def _trajectory(lines, t):
    """q, dq, ddq of eqs. (7)-(10) written out (the oracle; not core's error_on_line)."""
    q, dq, ddq = [], [], []
    for i, d in enumerate(lines):
        if t < d.t_f:
            e = d.e0 * math.exp(-d.A * t * t / 2.0)                          # (7)
            de = -d.A * t * e                                                 # (8)
            dde = -d.A * e + d.A**2 * t * t * e                               # d/dt of (8)
        else:
            e = d.e0 * math.exp(d.c_f * (d.c_f - 2.0 * d.A * t) / (2.0 * d.A))  # (9)
            de = -d.c_f * e                                                   # (10)
            dde = d.c_f**2 * e
        q.append(Q_D[i] + e)
        dq.append(de)
        ddq.append(dde)
    return np.array(q), np.array(dq), np.array(ddq)


# ---------------------------------------------------------------------- closed forms
def test_designed_torque_is_rnea_on_the_designed_trajectory():
    lines = _lines()
    rng = np.random.default_rng(3)
    t_f = max(d.t_f for d in lines)
    times = np.concatenate([[0.0], rng.uniform(0.0, 3.0 * t_f, 40), [d.t_f for d in lines]])
    got = td.designed_torque(UR5, lines, Q_D, times)
    data = UR5.pin_model.createData()
    for k, t in enumerate(times):
        want = pin.rnea(UR5.pin_model, data, *_trajectory(lines, t))
        # the same RNEA on the same numbers up to the rounding of exp: 1e-9 relative
        np.testing.assert_allclose(got[k], want, rtol=1e-9, atol=1e-9)
    # a scaled nominal model (paper 001's factors): D^ ddq + C^ dq + G^ from its own methods
    nominal = UR5.scaled(ModelScale(inertia=0.95, coriolis=0.8, gravity=0.9))
    got = td.designed_torque(nominal, lines, Q_D, times)
    for k, t in enumerate(times):
        q, dq, ddq = _trajectory(lines, t)
        want = (nominal.inertia(q) @ ddq + nominal.coriolis(q, dq) @ dq + nominal.gravity(q))
        np.testing.assert_allclose(got[k], want, rtol=1e-9, atol=1e-9)


def test_peak_torque_is_the_maximum_over_a_much_finer_sampling():
    lines = _lines()
    peak, when = td.peak_torques(UR5, lines, Q_D)
    t_end = 6.0 / C_F + max(d.t_f for d in lines)
    dense = np.concatenate([np.linspace(0.0, t_end, 20001),
                            [np.nextafter(d.t_f, 0.0) for d in lines]])
    dense_peak = np.abs(td.designed_torque(UR5, lines, Q_D, dense)).max(axis=0)
    # the design's peak is reached (it is a value of the motion) and no finer sample beats it
    # by more than the 1e-9 relative tolerance of the refinement
    assert np.all(peak >= dense_peak * (1.0 - 1e-9)), (peak, dense_peak)
    at = [abs(td.designed_torque(UR5, lines, Q_D, [w])[0, i]) if math.isfinite(w) else peak[i]
          for i, w in enumerate(when)]
    np.testing.assert_allclose(at, peak, rtol=1e-9)
    # the grid alone is a lower bound within the 1e-4 its spacing promises
    grid_peak, _ = td.peak_torques(UR5, lines, Q_D, refine=False)
    assert np.all(grid_peak <= peak * (1 + 1e-12)) and np.all(grid_peak >= peak * (1 - 1e-4))


@pytest.mark.parametrize('limits', [LIMITS, [150, 150, 150, 28, 28, 0.8],
                                    [40, 150, 150, 28, 28, 28]],
                         ids=['urdf', 'wrist3_interior_peak', 'shoulder_pan'])
def test_feasible_rate_is_the_largest_that_meets_the_limit(limits):
    limits = np.asarray(limits, dtype=float)
    paper = _lines()
    m = td.torque_limited(UR5, paper, Q_D, limits)
    assert 0.0 < m.scale < 1.0 and m.binding is not None
    b = m.binding
    assert all(d.branch == 'torque' for d in m.lines)
    # every rate is the common factor times section 3's, and stays within (13) and (18)
    for d, p in zip(m.lines, paper):
        assert d.A == pytest.approx(m.scale * p.A, rel=1e-15) and d.paper_branch == p.branch
        assert d.t_f == pytest.approx(C_F / d.A, rel=1e-15)
        assert d.itae == pytest.approx(dz.itae(d.A, d.e0, C_F), rel=1e-15)
        assert dz.peak_velocity(d.A, d.e0, C_F) <= d.v_max * (1 + 1e-12)
        assert d.A * abs(d.e0) <= A_MAX * (1 + 1e-12)
        assert d.itae > p.itae  # the price: J of eq. (12) grows as A falls
    peak = m.peak_torque
    assert np.all(peak <= limits * (1 + 1e-12)), peak
    assert peak[b] == pytest.approx(limits[b], rel=1e-8)
    # a slightly larger common factor breaks the binding joint's limit
    for f in (1 + 1e-6, 1 + 1e-5):
        over, _ = td.peak_torques(UR5, td.scaled_lines(paper, m.scale * f), Q_D)
        assert over[b] > limits[b], (f, over[b], limits[b])
    print(f'limits {limits.tolist()}: scale {m.scale:.9g}, binding joint {b + 1} at '
          f't = {m.lines[b].peak_time:.4g} s')


def test_a_loose_limit_gives_paper_000s_design():
    paper = _lines()
    m = td.torque_limited(UR5, paper, Q_D, LIMITS * 10.0)
    assert m.scale == 1.0 and m.binding is None
    for d, p in zip(m.lines, paper):
        assert (d.A, d.t_f, d.itae, d.branch) == (p.A, p.t_f, p.itae, p.branch)
        assert 0.0 < d.peak_torque < d.effort_limit
    # and on paper 000's own arm and example (URDF effort 50 N m): A = 1.1072, 3.8197 1/s^2
    planar = load_model('planar_2dof')
    q_d = np.array([math.pi / 4, math.pi / 7])
    m = td.design_motion(planar, q_d + [math.pi, math.pi / 3], q_d, 2.0, 4.0, [1.0, 2.0])
    assert [round(d.A, 4) for d in m.lines] == [1.1072, 3.8197]
    assert [d.branch for d in m.lines] == ['v3', 'a']


def test_no_rate_meets_a_limit_below_the_static_torque():
    # the shoulder lift holds the arm against gravity: ~60 N m along this path
    lim = LIMITS.copy()
    lim[1] = 20.0
    with pytest.raises(dz.DesignError, match=r'shoulder_lift_joint: the static torque .* effort limit 20'):
        td.torque_limited(UR5, _lines(), Q_D, lim)
    # the controller keeps section 3's lines then (and saturates), saying why
    law = DiscreteTvslLaw(UR5, Q_D, v_max=UR5.velocity_limits, a_max=A_MAX, c_f=C_F,
                          sample_time=T, effort_limits=lim, torque_feasible=True)
    law.start(0.0, Q0, np.zeros(6))
    assert [d.A for d in law.designs] == [d.A for d in _lines()]
    assert 'static torque' in law.torque_infeasible
    with pytest.raises(dz.DesignError, match='finite a_max'):  # A = inf: a velocity step
        td.design_motion(UR5, Q_D + [0.01, 0, 0, 0, 0, 0], Q_D, 3.0, math.inf, 3.0)


# ---------------------------------------------------------------------- closed loop, in process
def _closed_loop(torque_feasible: bool, horizon: float = 3.0) -> dict:
    law = DiscreteTvslLaw(UR5, Q_D, v_max=UR5.velocity_limits, a_max=A_MAX, c_f=C_F,
                          sample_time=T, effort_limits=LIMITS, torque_feasible=torque_feasible)
    r = simulate(UR5, law, sample_time=T, duration=horizon, q0=Q0, effort_limits=LIMITS)
    J = np.array([dz.itae(d.A, d.e0, d.c_f, horizon=horizon) for d in law.designs])
    m = r.metrics()
    return {'designs': law.designs, 'saturated': r.saturated.any(axis=1).sum(), 'itae': m.itae,
            'per_joint': r.saturated.sum(axis=0), 'loss': m.itae / J - 1.0,
            'peak_u': np.abs(r.u).max(axis=0), 'peak_v': m.max_abs_velocity,
            'peak_a': m.max_abs_acceleration}


def _printed(pattern):
    """The groups of `pattern` in the docs' words (the UR5 table and its prose, docs/results.md):
    the literals the tests hold."""
    words = ' '.join(readme_tables.docs_text().split())
    m = re.search(pattern, words)
    assert m, pattern
    return m.groups()


def _at(x, printed):
    """`x` prints as `printed` at its printed decimals (a sign or a trailing % aside)."""
    dec = len(printed.split('.')[1]) if '.' in printed else 0
    return f'{x:.{dec}f}' == f'{float(printed):.{dec}f}'


#: The docs' UR5 table: the row of each design, then the prose under it.
ROW_ON = (r"\| `tvsl.torque_feasible` true \(lambda = (\S+), binds on (\S+) at t = (\S+)\) \| "
          r"(\d+) \| (\S+) \.\.\. (\S+) % \| (\S+) rad s\^2 \|")
ROW_OFF = (r"\| false \(section 3's lines\) \| (\d+) \(all (\S+)\) \| ([^|]+) % \| "
           r"(\S+) rad s\^2 \|")
PROSE = (r"ITAE (\d+)-(\d+) % above its own eq\. \(12\) on the coupled shoulder/elbow/wrist "
         r"joints, and the peaks overshoot the limits the lines were designed for \(elbow (\S+) "
         r"rad/s against (\S+), (\d+) rad/s\^2 against (\d+), the mean over 20 ms windows\)\. "
         r"With it the design's promise holds \(max \|u\| (\S+) of the shoulder's limit, in "
         r"process and through DDS in lockstep\), at the price of slower lines: the sum of ITAE "
         r"is (\S+) % higher than the saturating run's")


def test_the_ur5_set_up_is_the_docs():
    """The set-up line above the docs' UR5 table: the effort limits (the URDF's), a_max, c_f,
    e(0), q_d, T and the horizon are the ones the table's runs use. In-process, no run. Fails
    if the docs or this file's constants change alone."""
    lists = r'\[([^\]]+)\]'
    limits, a_max, c_f, e0, q_d, t_ms, horizon = _printed(
        r"Measured on the UR5 of example-robot-data \(URDF limits (\S+) N m, the URDF's velocity "
        rf"limits, a_max = (\S+) rad/s\^2, c_f = (\S+) 1/s, e\(0\) = {lists} rad, q_d = {lists} "
        r"rad, `tvsl_discrete`, T = (\S+) ms, (\S+) s in process")
    assert [float(x) for x in limits.split('/')] == LIMITS.tolist()
    assert (float(a_max), float(c_f), float(t_ms) * 1e-3) == (A_MAX, C_F, T)
    assert [float(x) for x in e0.split(',')] == E0.tolist()
    assert [float(x) for x in q_d.split(',')] == Q_D.tolist()
    assert float(horizon) == _closed_loop.__defaults__[0]


def test_torque_feasible_lines_never_saturate_and_keep_eq12_on_ur5():
    """The docs' UR5 table and its prose, every figure at its printed digits."""
    on, off = _closed_loop(True), _closed_loop(False)
    print('UR5, a_max 60, c_f 3, T 2 ms, 3 s: torque_feasible on | off')
    print(f'  saturated steps    {on["saturated"]:5d} | {off["saturated"]:5d} '
          f'(per joint {off["per_joint"].tolist()})')
    print(f'  ITAE / eq. 12 - 1  {np.round(on["loss"] * 100, 4).tolist()} % | '
          f'{np.round(off["loss"] * 100, 2).tolist()} %')
    print(f'  ITAE [rad s^2]     {np.round(on["itae"], 4).tolist()} | '
          f'{np.round(off["itae"], 4).tolist()}')
    print(f'  max |u| / limit    {np.round(on["peak_u"] / LIMITS, 6).tolist()} | '
          f'{np.round(off["peak_u"] / LIMITS, 6).tolist()}')
    print(f'  A [1/s^2]          {[round(d.A, 3) for d in on["designs"]]} | '
          f'{[round(d.A, 3) for d in off["designs"]]}')
    assert on['saturated'] == 0 and np.all(on['peak_u'] < LIMITS)
    # the promise: ITAE within 2 % of the torque-feasible design's eq. (12)
    assert np.all(np.abs(on['loss']) < 0.02), on['loss']
    # without the constraint paper 000's lines ask for more than the shoulder has
    assert off['saturated'] > 0 and off['per_joint'][1] > 0
    assert np.max(off['loss']) > 0.02, off['loss']
    # the table: lambda, the binding joint and when (the design's peak times), the losses
    lam, joint, when, sat_on, lo, hi, sum_on = _printed(ROW_ON)
    m = td.design_motion(UR5, Q0, Q_D, UR5.velocity_limits, A_MAX, C_F)
    _, t_peak = td.peak_torques(UR5, m.lines, Q_D)
    assert _at(m.scale, lam) and UR5.joint_names[m.binding] == f'{joint}_joint'
    assert _at(t_peak[m.binding], when)
    assert [d.A for d in on['designs']] == [d.A for d in m.lines]  # the law's own design
    assert int(sat_on) == on['saturated']
    assert _at(100 * on['loss'].min(), lo) and _at(100 * on['loss'].max(), hi), on['loss']
    assert _at(on['itae'].sum(), sum_on)
    sat_off, where, losses, sum_off = _printed(ROW_OFF)
    assert int(sat_off) == off['saturated'] == off['per_joint'][UR5.joint_names.index(
        f'{where}_joint')]
    losses = losses.split(', ')
    assert len(losses) == 6 and all(_at(100 * x, p) for x, p in zip(off['loss'], losses)), \
        (np.round(100 * off['loss'], 3), losses)
    assert _at(off['itae'].sum(), sum_off)
    # the prose
    lo, hi, v, v_lim, a, a_lim, u_on, price = _printed(PROSE)
    coupled = 100 * off['loss'][1:4]  # shoulder_lift, elbow, wrist_1
    assert _at(coupled.min(), lo) and _at(coupled.max(), hi), coupled
    elbow = UR5.joint_names.index('elbow_joint')
    assert _at(off['peak_v'][elbow], v) and _at(UR5.velocity_limits[elbow], v_lim)
    assert _at(off['peak_a'][elbow], a) and _at(A_MAX, a_lim)
    assert _at(on['peak_u'][m.binding] / LIMITS[m.binding], u_on)
    assert _at(100 * (on['itae'].sum() / off['itae'].sum() - 1), price)


# ---------------------------------------------------------------------- the CLI
def test_tvsl_design_cli_model_json():
    fmt = lambda xs: ','.join(repr(float(x)) for x in xs)  # noqa: E731
    res = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.tvsl_design', '--model',
                          ur5_path(), '--q0', fmt(Q0), '--target', fmt(Q_D), '--a-max',
                          str(A_MAX), '--c-f', str(C_F), '--json'], capture_output=True,
                         text=True, cwd=REPO, timeout=120)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    want = td.design_motion(UR5, Q0, Q_D, UR5.velocity_limits, A_MAX, C_F)
    assert out['binding_joint'] == UR5.joint_names[want.binding]
    assert out['scale'] == pytest.approx(want.scale, rel=1e-12)
    for j, d, nm in zip(out['joints'], want.lines, UR5.joint_names):
        assert {'A', 't_f', 'itae', 'branch', 'peak_torque', 'effort_limit'} <= set(j)
        assert j['name'] == nm and j['branch'] == 'torque'
        assert j['A'] == pytest.approx(d.A, rel=1e-12)
        assert j['effort_limit'] == d.effort_limit and j['peak_torque'] <= j['effort_limit']
    # the --e0 form is unchanged, and a broken rule exits 2 naming it
    res = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.tvsl_design', '--model',
                          ur5_path(), '--q0', fmt(Q0), '--target', fmt(Q_D), '--c-f', '3',
                          '--effort-limits', '150,20,150,28,28,28'], capture_output=True,
                         text=True, cwd=REPO, timeout=120)
    assert res.returncode == 2 and 'shoulder_lift_joint: the static torque' in res.stderr


# ---------------------------------------------------------------------- through DDS
# its waits: the pair's start-up (2 x 30 s), 300 s for arm_sim's run (pytest.ini: 300)
@pytest.mark.timeout(2 * 30 + 300 + 60)
def test_lockstep_nodes_ur5_torque_feasible(ros, probe, tmp_path):
    """arm_sim + smc_controller (tvsl_discrete, tvsl.torque_feasible default) on the UR5: the
    controller logs the torque design, and no step's applied torque reaches the URDF limit."""
    horizon = 0.8  # [s] covers every t_f (<= 0.36 s) and the peak torques (t = 0)
    def common():  # fresh lists: rcl's params-file parser refuses YAML aliases
        return {'model': ur5_path(), 'sample_time': T, 'effort_limits': LIMITS.tolist()}
    cfg = {'arm_sim': {'ros__parameters': {**common(), 'initial_positions': Q0.tolist(),
                                           'lockstep': True, 'publish_clock': True,
                                           'duration': horizon}},
           'smc_controller': {'ros__parameters': {
               **common(), 'use_sim_time': True, 'law': 'tvsl_discrete',
               'target_positions': Q_D.tolist(), 'tvsl': {
                   'v_max': UR5.velocity_limits.tolist(), 'a_max': [A_MAX], 'c_f': [C_F]}}}}
    params = tmp_path / 'ur5.yaml'
    params.write_text(yaml.safe_dump(cfg))
    states, refs, _, launch = start_lockstep_pair(ros, probe, params=str(params))
    probe.start()
    sim, ctl = launch()
    code, sim_out = finish(ros, sim, timeout=300.0)
    ctl_out = ros.stop(ctl)
    assert code == 0, sim_out
    want = td.design_motion(UR5, Q0, Q_D, UR5.velocity_limits, A_MAX, C_F)
    logged = {nm: (branch, peak) for nm, branch, peak in re.findall(
        r'design (\S+): .* branch (\S+), peak torque (\S+) of limit', ctl_out)}
    assert set(logged) == set(UR5.joint_names), ctl_out
    for nm, d in zip(UR5.joint_names, want.lines):
        assert logged[nm][0] == 'torque'
        assert float(logged[nm][1]) == pytest.approx(d.peak_torque, rel=1e-5)
    js = by_stamp(states)
    effort = np.array([js[k].effort for k in sorted(js)])
    assert len(js) >= round(horizon / T)
    print(f'DDS lockstep UR5: {len(js)} states, max |effort| / limit '
          f'{np.round(np.abs(effort).max(axis=0) / LIMITS, 7).tolist()}')
    # arm_sim clamps at the limit, so |effort| == limit would mean a saturated step
    assert np.all(np.abs(effort) < LIMITS)
    u_on = _printed(PROSE)[6]  # the docs' 'max |u| 0.99997 ... through DDS in lockstep'
    assert _at(np.abs(effort).max(axis=0)[want.binding] / LIMITS[want.binding], u_on)
    assert re.search(r'saturated steps shoulder_pan_joint: 0, shoulder_lift_joint: 0', ctl_out)


def test_designed_motion_is_each_joints_error_on_line_bit_for_bit():
    """designed_motion evaluates eqs. (7)-(10) for all rotating joints in one call of
    error_on_line; each column is the per-joint call's, to the bit, on both sides of every t_f."""
    lines = dz.design_lines([1.5, -1.2, 0.3, 1e-4, -2.0], [2, 1, 3, 1, 1], [4, 2, 5, 3, 2],
                            [1, 2, 3, 2, 1])
    t = np.concatenate([np.linspace(0.0, 5.0, 2001), [d.t_f for d in lines],
                        [np.nextafter(d.t_f, 0.0) for d in lines]])
    q_d = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    q, dq, ddq = td.designed_motion(t, lines, q_d)
    for i, d in enumerate(lines):
        e, de, dde = dz.error_on_line(t, d.A, d.e0, d.c_f)
        assert np.array_equal(q[:, i], q_d[i] + e)
        assert np.array_equal(dq[:, i], de) and np.array_equal(ddq[:, i], dde)
