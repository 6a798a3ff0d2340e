"""Chattering: sign switching against the boundary layer of paper 001 eq. (47), DLSMC and DTSMC.

sgn(s) is replaced by s / (|s| + delta) (eq. 47), delta = 0 is the pure sign. For each law and
width delta, paper 001's section 5 scenario (T = 2 ms) is run for 10 s; over the steady state
t >= 3 s, per joint:

- chattering index: total variation of u per second, sum |u(k+1) - u(k)| / duration [N m/s];
- tracking error: rms e [rad, m]; and max |s| [rad/s].

The figure plots chattering index against tracking error, one point per delta: the trade-off
curve of eq. (47).
"""
from __future__ import annotations

import numpy as np

from .common import STEADY_STATE_FROM, rms, scenario, steady
from .runner import run_many

NAME = 'chattering'
FIGURES = ('chattering.png', 'chattering_torque.png')
LAWS = ('dlsmc', 'dtsmc')
SCENARIOS = {'dlsmc': 'paper001_dlsmc', 'dtsmc': 'paper001_dtsmc'}
DEFAULT_SAMPLES = 10           # boundary widths, delta = 0 included
DELTA_RANGE = (1e-3, 1.0)      # [rad/s]
DURATION = 10.0
WINDOW = (5.0, 6.0)            # [s] torque excerpt for the second figure
EXCERPT_DELTA = 0.03           # [rad/s] the boundary width shown against the sign


def deltas(samples: int) -> np.ndarray:
    k = max(int(samples), 2)
    g = np.geomspace(*DELTA_RANGE, k - 1)
    nice = np.array([float(f'{x:.2g}') for x in g])  # 0.001, 0.0024, 0.0056, 0.013, ...
    return np.concatenate([[0.0], np.unique(nice)])


def run_one(law: str, delta: float, duration: float = DURATION, excerpt: bool = False) -> dict:
    sc = scenario(SCENARIOS[law])
    n = len(sc.plant['initial_positions'])
    r = sc.with_overrides(controller={'dsmc.boundary': [float(delta)] * n}).simulate(
        duration=duration)
    late = steady(r)
    u = r.u[late]
    span = r.t[late][-1] - r.t[late][0]
    e = (r.q - r.q_d)[late]
    out = {'law': law, 'delta': float(delta),
           'chattering_rate': np.sum(np.abs(np.diff(u, axis=0)), axis=0) / span,
           'rms_error': rms(e), 'max_abs_error': np.max(np.abs(e), axis=0),
           'max_abs_s': np.max(np.abs(r.s[late]), axis=0),
           'max_abs_torque_steady': np.max(np.abs(u), axis=0),
           'chattering_total': r.metrics().chattering}
    if excerpt:
        w = (r.t >= WINDOW[0]) & (r.t <= WINDOW[1])
        out['series'] = {'t': r.t[w], 'u': r.u[w], 's': r.s[w]}
    return out


def run(samples: int | None = None, workers=None, scheduler=None, duration: float = DURATION,
        laws=LAWS, widths=None) -> dict:
    """Every law at every boundary width (`widths` [rad/s], 0 first: a part of the grid, else
    `samples` of `deltas`); the study result."""
    ds = deltas(samples or DEFAULT_SAMPLES) if widths is None else np.asarray(widths, float)
    if ds[0] != 0.0:
        raise ValueError('the first width must be 0 (the sign law every ratio is against)')
    show = {0.0, float(ds[np.argmin(np.abs(ds - EXCERPT_DELTA))])}
    tasks = [dict(law=law, delta=float(d), duration=duration, excerpt=float(d) in show)
             for law in laws for d in ds]
    runs = run_many(run_one, tasks, workers=workers, scheduler=scheduler)
    rows, findings, series = [], {}, {}
    for law in laws:
        mine = [r for r in runs if r['law'] == law]
        sign = mine[0]
        n = sign['rms_error'].size
        findings[law] = {
            'sign': {k: sign[k] for k in ('chattering_rate', 'rms_error', 'max_abs_s')},
            'per_delta': [{'delta': r['delta'],
                           'chattering_vs_sign': r['chattering_rate'] / sign['chattering_rate'],
                           'error_vs_sign': r['rms_error'] / sign['rms_error']} for r in mine],
        }
        # smallest delta that cuts the chattering index of every joint by 10x, and its price
        cut = [r for r in mine[1:] if np.all(r['chattering_rate'] <= 0.1 * sign['chattering_rate'])]
        findings[law]['first_delta_10x_less_chattering'] = (
            {'delta': cut[0]['delta'], 'error_vs_sign': cut[0]['rms_error'] / sign['rms_error']}
            if cut else None)
        series[law] = {r['delta']: r['series'] for r in mine if 'series' in r}
        for r in mine:
            for j in range(n):
                rows.append({'law': law, 'delta': r['delta'], 'joint': j + 1,
                             **{k: r[k][j] for k in ('chattering_rate', 'rms_error',
                                                     'max_abs_error', 'max_abs_s',
                                                     'max_abs_torque_steady',
                                                     'chattering_total')}})
    return {'study': NAME,
            'settings': {'laws': list(laws), 'scenarios': [SCENARIOS[x] for x in laws],
                         'deltas': ds, 'duration': duration,
                         'steady_state_from': STEADY_STATE_FROM, 'excerpt_window': WINDOW},
            'findings': findings, 'rows': rows, 'series': series}


def plot(result: dict, out_dir):
    from .figures import plot_chattering_study
    return plot_chattering_study(result, out_dir)
