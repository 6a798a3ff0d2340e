"""Robustness: Monte Carlo over model errors, disturbance amplitude and friction, per law.

Each sample draws seven numbers u_0..u_6 ~ U(0, 1) (one generator, ``seed``), mapped to

==================  ===========================  ============================================
what                paper 001 (SCARA, tracking)  paper 000 (planar arm, set-point)
==================  ===========================  ============================================
D^ factor           0.8 + 0.4 u_0  (paper 0.95)  same
C^ factor           0.6 + 0.8 u_1  (paper 0.8)   same
G^ factor           0.8 + 0.4 u_2  (paper 0.9)   same
F^ factor           0.8 + 0.4 u_3  (paper 0.95)  (the controller models no friction)
disturbance         3 u_4 x 0.2 sin(3t) (eq. 50)  3 u_4 x [0.3 cos 10t, 0.4 cos 5t] N m
plant viscous       12 (0.8 + 0.4 u_5) N m s/rad  0.2 u_5 N m s/rad (unmodelled)
plant Coulomb       0.6 u_6 N m (paper 0.2)      0.2 u_6 N m (unmodelled)
==================  ===========================  ============================================

The same draws are used for every law (common random numbers: differences between laws are
not sampling noise). The controller's nominal friction is the model's own (eq. 49) scaled by
F^; the plant's friction is the drawn one, so friction is a model error too. Law (5) keeps
gamma = [0.3, 0.4] N m: for u_4 > 1/3 its condition gamma >= d_max is broken on purpose.

Per run and joint: ITAE (eq. 11 over the run), max |u|, chattering = total variation of u
(whole run, and per second of the steady state t >= 3 s), rms error in the steady state, and
for the TVSL laws ITAE / eq. (12). Reported: percentiles per law and joint, the runs that
diverged, and per factor (and |F_v / F^_v - 1|, the viscous friction the controller gets
wrong) the effect on the ITAE summed over joints: median ITAE of the runs in the top third of
the factor's range over that of the bottom third, with the Spearman rank correlation.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.design import tvsl_lines
from .common import STEADY_STATE_FROM, rms, scenario, steady
from .runner import run_many

NAME = 'robustness'
FIGURES = ('robustness.png', 'robustness_sensitivity.png')
LAWS = ('dlsmc', 'dtsmc', 'tvsl_discrete', 'tvsl')
SCENARIO = {'dlsmc': 'paper001_dlsmc', 'dtsmc': 'paper001_dtsmc',
            'tvsl_discrete': 'paper000', 'tvsl': 'paper000'}
DURATION = {'paper001_dlsmc': 10.0, 'paper001_dtsmc': 10.0, 'paper000': 6.0}  # [s]
DEFAULT_SAMPLES = 30
SEED = 20260
FACTORS = ('inertia', 'coriolis', 'gravity', 'friction_estimate', 'disturbance',
           'plant_viscous', 'plant_coulomb')
#: Not drawn but computed from the draws (paper 001 only): |F_v (plant) / F^_v - 1|.
DERIVED = ('abs_viscous_mismatch',)
METRICS = ('itae', 'max_abs_torque', 'chattering', 'chattering_rate_steady', 'rms_error_steady')


def draws(samples: int, seed: int = SEED) -> np.ndarray:
    """(samples, 7) uniforms in [0, 1), the same for every law."""
    return np.random.default_rng(int(seed)).random((int(samples), len(FACTORS)))


def overrides(name: str, u) -> tuple[dict, dict, dict]:
    """(plant, controller, factors) overrides of scenario `name` for one draw `u`."""
    sc = scenario(name)
    n = len(sc.plant['initial_positions'])
    f = {'inertia': 0.8 + 0.4 * u[0], 'coriolis': 0.6 + 0.8 * u[1],
         'gravity': 0.8 + 0.4 * u[2], 'friction_estimate': 0.8 + 0.4 * u[3],
         'disturbance': 3.0 * u[4]}
    amp = np.asarray(sc.plant['disturbance.amplitude'], dtype=float) * f['disturbance']
    if name.startswith('paper001'):
        f['plant_viscous'], f['plant_coulomb'] = 12.0 * (0.8 + 0.4 * u[5]), 0.6 * u[6]
        # what the controller gets wrong: F_v (plant) / F^_v (controller) - 1
        f['abs_viscous_mismatch'] = abs(f['plant_viscous'] / (12.0 * f['friction_estimate'])
                                        - 1.0)
    else:
        f['plant_viscous'], f['plant_coulomb'] = 0.2 * u[5], 0.2 * u[6]
        f['abs_viscous_mismatch'] = math.nan  # the controller models no friction at all
    plant = {'disturbance.amplitude': amp.tolist(),
             'friction.viscous': [f['plant_viscous']] * n,
             'friction.coulomb': [f['plant_coulomb']] * n}
    controller = {'model_scale.inertia': f['inertia'], 'model_scale.coriolis': f['coriolis'],
                  'model_scale.gravity': f['gravity'],
                  'model_scale.friction': f['friction_estimate']}
    return plant, controller, f


def run_one(law: str, u, sample: int = 0) -> dict:
    """One Monte Carlo run of `law` for the draw `u`."""
    name = SCENARIO[law]
    plant, controller, f = overrides(name, u)
    controller['law'] = law
    sc = scenario(name, plant=plant, controller=controller)
    dur = DURATION[name]
    with np.errstate(all='ignore'):
        r = sc.simulate(duration=dur)
        finite = bool(np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.u)))
        m = r.metrics()
        late = steady(r)
        e = r.q - r.q_d
        tv_late = np.sum(np.abs(np.diff(r.u[late], axis=0)), axis=0)
        span = max(r.t[late][-1] - r.t[late][0], 1e-12)
        out = {'law': law, 'sample': int(sample), 'scenario': name, 'factors': f,
               'finite': finite, 'itae': m.itae, 'max_abs_torque': m.max_abs_torque,
               'chattering': m.chattering, 'chattering_rate_steady': tv_late / span,
               'rms_error_steady': rms(e[late]), 'final_abs_error': m.final_abs_error}
    if law.startswith('tvsl'):
        c = sc.controller
        e0 = e[0]
        nj = e0.size
        bc = lambda k: np.broadcast_to(np.asarray(c[k], float), (nj,))
        ds = tvsl_lines.design_lines(e0, bc('tvsl.v_max'), bc('tvsl.a_max'), bc('tvsl.c_f'))
        out['itae_eq12'] = np.array([tvsl_lines.itae(d.A, d.e0, d.c_f, horizon=dur) for d in ds])
        out['itae_ratio'] = out['itae'] / out['itae_eq12']
    return out


def _pct(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {k: None for k in ('p5', 'median', 'p95', 'max', 'mean')}
    return {'p5': float(np.percentile(x, 5)), 'median': float(np.median(x)),
            'p95': float(np.percentile(x, 95)), 'max': float(np.max(x)),
            'mean': float(np.mean(x))}


def run(samples: int | None = None, workers=None, scheduler=None, seed: int = SEED,
        laws=LAWS) -> dict:
    """`samples` draws per law; the study result."""
    u = draws(samples or DEFAULT_SAMPLES, seed)
    tasks = [dict(law=law, u=u[i].tolist(), sample=i) for i in range(len(u)) for law in laws]
    runs = run_many(run_one, tasks, workers=workers, scheduler=scheduler)
    rows, findings = [], {}
    for law in laws:
        mine = [r for r in runs if r['law'] == law]
        n = len(mine[0]['itae'])
        metrics = METRICS + (('itae_ratio',) if 'itae_ratio' in mine[0] else ())
        summary = {k: [_pct([r[k][j] for r in mine]) for j in range(n)] for k in metrics}
        total = np.array([np.sum(r['itae']) for r in mine])
        spearman, effect = {}, {}
        from scipy.stats import spearmanr
        for fac in FACTORS + DERIVED:
            x = np.array([r['factors'][fac] for r in mine])
            ok = np.isfinite(total) & np.isfinite(x)
            if ok.sum() > 3 and np.ptp(x[ok]) > 0:
                spearman[fac] = float(spearmanr(x[ok], total[ok]).statistic)
                lo, hi = np.percentile(x[ok], (100 / 3, 200 / 3))
                effect[fac] = float(np.median(total[ok][x[ok] >= hi])
                                    / np.median(total[ok][x[ok] <= lo]))
        bad = [r['factors']['inertia'] for r in mine if not r['finite']]
        good = [r['factors']['inertia'] for r in mine if r['finite']]
        findings[law] = {'scenario': SCENARIO[law], 'runs': len(mine),
                         'diverged': int(len(bad)),
                         'inertia_factor_of_diverged_min': min(bad) if bad else None,
                         'inertia_factor_of_finite_max': max(good) if good else None,
                         'summary': summary, 'spearman_itae_total': spearman,
                         'effect_itae_total_top_vs_bottom_third': effect}
        for r in mine:
            for j in range(n):
                row = {'law': law, 'sample': r['sample'], 'joint': j + 1,
                       **{f'factor_{k}': v for k, v in r['factors'].items()},
                       'finite': r['finite']}
                row.update({k: r[k][j] for k in metrics})
                row['final_abs_error'] = r['final_abs_error'][j]
                rows.append(row)
    return {'study': NAME,
            'settings': {'laws': list(laws), 'scenarios': {k: SCENARIO[k] for k in laws},
                         'samples_per_law': int(len(u)), 'seed': int(seed),
                         'durations': DURATION, 'steady_state_from': STEADY_STATE_FROM,
                         'factors': list(FACTORS), 'draws': __doc__.split('\n\n')[1]},
            'findings': findings, 'rows': rows}


def plot(result: dict, out_dir):
    from .figures import plot_robustness_study
    return plot_robustness_study(result, out_dir)
