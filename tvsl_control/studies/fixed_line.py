"""TVSL against a time-invariant line of the same final slope under the same limits (paper 000).

Paper 000's example (planar arm, e(0) = [pi, pi/3] rad, v_max = 2 rad/s, a_max = 4 rad/s^2,
c_f = [1, 2] 1/s, its disturbance) is run with four laws, all sampled at T = 2 ms with the
plant's torque held:

- ``tvsl_discrete``: the TVSL, discrete-time law (steers onto the rotating line);
- ``tvsl``: law (5) as printed (sign switching, gamma = d_max);
- ``fixed_constant_rate``: the line s = de + c_f e, reached by ds/dt = -k sgn(s) with the
  largest k both limits allow (`core.control.fixed_line`; the analogue of choosing A_opt);
- ``fixed_saturated``: the same line, reached as fast as the limits allow (a_max until v_max,
  cruise, then the line).

Both fixed-line laws are built like ``tvsl_discrete`` (same one-step steering and lumped-error
observer), so only the line differs. Per joint: ITAE (eq. 11) measured and in closed form,
max |de|, max |dde| (20 ms means), time off the line (last t with |s| > 1 % of c_f |e(0)|).
A sweep scales e(0) (both joints) to show where each rival wins.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.design import tvsl_lines
from ..core.control import fixed_line as fl
from ..core.params.tables import build_plant, controller_model
from ..core.sim.loop import simulate
from .common import scenario
from .runner import run_many

NAME = 'fixed_line'
FIGURES = ('fixed_line.png', 'fixed_line_metrics.png')
LAWS = ('tvsl_discrete', 'tvsl', 'fixed_constant_rate', 'fixed_saturated')
FIXED = {'fixed_constant_rate': 'constant_rate', 'fixed_saturated': 'saturated'}
DEFAULT_SAMPLES = 9   # e(0) scale factors of the sweep
SCALE_RANGE = (0.25, 2.5)
DURATION = 10.0       # [s]
ON_LINE_TOL = 0.01    # |s| <= 1 % of c_f |e(0)| counts as on the line


def _setup(e0_scale: float):
    sc = scenario('paper000')
    q_d = np.asarray(sc.controller['target_positions'], dtype=float)
    e0 = np.asarray(sc.plant['initial_positions'], dtype=float) - q_d
    q0 = q_d + e0_scale * e0
    return sc.with_overrides(plant={'initial_positions': q0.tolist()}), q_d, q0 - q_d


def closed_forms(e0, v_max, a_max, c_f, horizon=math.inf) -> dict:
    """ITAE of the ideal motions per law family (eq. 12 for the TVSL, `core.control.fixed_line`)."""
    out = {'tvsl': [], 'fixed_constant_rate': [], 'fixed_saturated': []}
    for i in range(len(e0)):
        d = tvsl_lines.design_line(e0[i], v_max[i], a_max[i], c_f[i])
        out['tvsl'].append(tvsl_lines.itae(d.A, d.e0, d.c_f, horizon=horizon))
        for law, reaching in FIXED.items():
            f = fl.design_fixed_line(e0[i], v_max[i], a_max[i], c_f[i], reaching)
            out[law].append(fl.itae(f, horizon) if f.closed_form else math.nan)
    return out


def run_one(law: str, e0_scale: float = 1.0, duration: float = DURATION,
            series: bool = False) -> dict:
    """One closed-loop run of paper 000's motion with `law`, e(0) scaled by `e0_scale`."""
    sc, q_d, e0 = _setup(e0_scale)
    c = sc.controller
    v_max, a_max, c_f = (np.broadcast_to(np.asarray(c[k], float), e0.shape)
                         for k in ('tvsl.v_max', 'tvsl.a_max', 'tvsl.c_f'))
    if law in FIXED:
        setup = build_plant(sc.plant)
        law_obj = fl.FixedLineLaw(controller_model(c), q_d, v_max=v_max, a_max=a_max, c_f=c_f,
                                  sample_time=float(c['sample_time']), reaching=FIXED[law])
        r = simulate(setup.model, law_obj, sample_time=setup.sample_time, duration=duration,
                     q0=setup.q0, dq0=setup.dq0, disturbance=setup.disturbance,
                     effort_limits=setup.effort_limits)
    else:
        r = sc.with_overrides(controller={'law': law}).simulate(duration=duration)
    m = r.metrics()
    cf = closed_forms(e0, v_max, a_max, c_f, horizon=duration)
    family = 'tvsl' if law.startswith('tvsl') else law
    off = np.abs(r.s) > ON_LINE_TOL * c_f * np.abs(e0)
    t_off = np.array([r.t[np.flatnonzero(off[:, j])[-1]] if off[:, j].any() else 0.0
                      for j in range(e0.size)])
    out = {'law': law, 'e0_scale': float(e0_scale), 'e0': e0, 'v_max': v_max, 'a_max': a_max,
           'c_f': c_f, 'itae': m.itae, 'itae_closed_form': np.asarray(cf[family]),
           'itae_closed_form_tvsl': np.asarray(cf['tvsl']),
           'max_abs_velocity': m.max_abs_velocity, 'max_abs_acceleration': m.max_abs_acceleration,
           'max_abs_torque': m.max_abs_torque, 'largest_rise': m.largest_rise,
           'time_off_line': t_off}
    if series:
        from ..core.sim.metrics import windowed_acceleration
        ta, dde = windowed_acceleration(r.t, r.dq - r.dq_d)
        out['series'] = {'t': r.t, 'e': r.q - r.q_d, 'de': r.dq - r.dq_d, 's': r.s,
                         't_a': ta, 'dde': dde}
    return out


def scales(samples: int) -> np.ndarray:
    g = np.round(np.geomspace(*SCALE_RANGE, max(int(samples), 2)), 6)
    return np.unique(np.concatenate([g, [1.0]]))


def run(samples: int | None = None, workers=None, scheduler=None, duration: float = DURATION,
        laws=LAWS) -> dict:
    """The comparison at paper 000's e(0) and the e(0)-scale sweep; the study result."""
    sweep = scales(samples or DEFAULT_SAMPLES)
    tasks = [dict(law=law, e0_scale=float(k), duration=duration, series=(k == 1.0))
             for k in sweep for law in laws]
    runs = run_many(run_one, tasks, workers=workers, scheduler=scheduler)
    base = {r['law']: r for r in runs if r['e0_scale'] == 1.0}
    ref = base['tvsl_discrete'] if 'tvsl_discrete' in base else None
    n = len(runs[0]['e0'])
    rows, findings = [], {'paper_example': {}, 'itae_vs_tvsl_discrete_percent': {}}
    for r in runs:
        for j in range(n):
            rows.append({'law': r['law'], 'e0_scale': r['e0_scale'], 'joint': j + 1,
                         'e0': r['e0'][j], 'itae': r['itae'][j],
                         'itae_closed_form': r['itae_closed_form'][j],
                         'itae_closed_form_tvsl': r['itae_closed_form_tvsl'][j],
                         'max_abs_velocity': r['max_abs_velocity'][j],
                         'v_max': r['v_max'][j],
                         'max_abs_acceleration': r['max_abs_acceleration'][j],
                         'a_max': r['a_max'][j], 'max_abs_torque': r['max_abs_torque'][j],
                         'time_off_line': r['time_off_line'][j],
                         'largest_rise': r['largest_rise'][j]})
    for law, r in base.items():
        findings['paper_example'][law] = {
            k: r[k] for k in ('e0', 'itae', 'itae_closed_form', 'max_abs_velocity',
                              'max_abs_acceleration', 'max_abs_torque', 'time_off_line')}
        findings['paper_example'][law]['velocity_ratio'] = r['max_abs_velocity'] / r['v_max']
        findings['paper_example'][law]['acceleration_ratio'] = \
            r['max_abs_acceleration'] / r['a_max']
        if ref is not None:
            findings['itae_vs_tvsl_discrete_percent'][law] = 100.0 * (r['itae'] / ref['itae'] - 1)
    # which rival wins where (closed loop, ITAE per joint relative to tvsl_discrete)
    wins = {}
    if ref is not None:
        for law in laws:
            if law == 'tvsl_discrete':
                continue
            pts = []
            for k in sweep:
                a = next(r for r in runs if r['law'] == law and r['e0_scale'] == k)
                b = next(r for r in runs if r['law'] == 'tvsl_discrete' and r['e0_scale'] == k)
                pts.append({'e0_scale': k, 'itae_ratio': a['itae'] / b['itae']})
            wins[law] = pts
    findings['sweep_itae_ratio_to_tvsl_discrete'] = wins
    # dense closed-form curves for the figure
    c0 = runs[0]
    dense = np.geomspace(0.1, 3.0, 120)
    curves = {'scale': dense}
    for law in ('tvsl', 'fixed_constant_rate', 'fixed_saturated'):
        curves[law] = np.array([closed_forms(k * base[laws[0]]['e0'], c0['v_max'], c0['a_max'],
                                             c0['c_f'])[law] for k in dense])
    return {'study': NAME,
            'settings': {'scenario': 'paper000', 'laws': list(laws), 'duration': duration,
                         'e0_scales': sweep, 'on_line_tolerance': ON_LINE_TOL,
                         'fixed_line_definition': fl.__doc__.split('\n\n')[0]},
            'findings': findings, 'rows': rows,
            'series': {'runs': {law: r.get('series') for law, r in base.items()},
                       'limits': {'v_max': c0['v_max'], 'a_max': c0['a_max']},
                       'sweep': {law: {'scale': [r['e0_scale'] for r in runs if r['law'] == law],
                                       'itae': [r['itae'] for r in runs if r['law'] == law]}
                                 for law in laws},
                       'curves': curves, 'base': {law: {'itae': r['itae']}
                                                  for law, r in base.items()}}}


def plot(result: dict, out_dir):
    from .figures import plot_fixed_line_study
    return plot_fixed_line_study(result, out_dir)
