r"""Sampling time: paper 001's DLSMC and DTSMC as T grows (Figs. 7-8); where the QSM is lost.

Paper 001's section 5 scenarios (`config/paper001_*.yaml`) are run for a log-spaced sweep of T
from 2 ms past the paper's 40 ms, then on a finer grid inside the bracket where the quasi-sliding
mode (QSM) is first lost. Per run and joint, over the steady state t >= 3 s:

- tracking error: rms and max |e|;
- max |s| against the band of eq. (17), Delta_17 = eps_max T / (1 - h T), with eps_max the
  largest switching gain eps(k) of eq. (51)/(52) in the steady state (what the paper's
  eq. (34) calls eps_max);
- eq. (34): T is admissible for a required band Delta_max when T < 2 Delta_max /
  (eps_max + h Delta_max + delta_A). Solved for the band, the smallest Delta_max eq. (34)
  admits at T is Delta_34(T) = T (eps_max + delta_A) / (2 - h T): drawn on the same axes as
  max |s| and Delta_17. For the required band ``band_req`` (Remark 4's "needed precision",
  default 0.1 rad/s) T_max is where Delta_34(T) reaches it.

When is the QSM lost?  The QSM is the motion Gao's reaching law (15) describes,
s(k+1) = (1 - h T) s(k) - T eps(k) sgn(s(k)). Everything else -- model errors, disturbance,
friction and the zero-order hold over T, which the Euler model (6) ignores -- is the one-step
residual r(k) = s(k+1) - (1 - h T) s(k) + T eps(k) sgn(s(k)). Sarpturk's condition (27) holds
at step k when the switching step wins: r(k) sgn(s(k)) < T eps(k) + h T |s(k)|. This study calls
the QSM **lost** at T when, in the steady state, on some joint, the residual is as large as the
switching step in the rms sense, rho = rms(r) / rms(T eps) >= 1 (or the run diverges). The
share of steady-state steps violating (27) is reported as well. (max |s| / Delta_17 is not a
usable test: eps(k) of eqs. (51)/(52) grows with the error, so the band of eq. (17) grows with
the failure it should reveal.)
"""
from __future__ import annotations

import math

import numpy as np

from .common import STEADY_STATE_FROM, rms, scenario, steady
from .runner import run_many

NAME = 'sampling'
FIGURES = ('sampling.png', 'sampling_time_series.png')
LAWS = ('dlsmc', 'dtsmc')
SCENARIOS = {'dlsmc': 'paper001_dlsmc', 'dtsmc': 'paper001_dtsmc'}
DEFAULT_SAMPLES = 24        # coarse grid points per law
T_MIN, T_MAX = 0.002, 0.16  # [s]; 1 - h T > 0 needs T < 0.5 s for h = 2
PAPER_T = (0.002, 0.004, 0.04)
PAPER_RANGE = (0.002, 0.04)
BAND_REQ = 0.1              # [rad/s] required band for T_max of eq. (34)
REFINE = 8                  # fine-grid points inside each law's bracket
DURATION = 10.0             # [s], as paper 001's figures
SERIES_T = (0.004, 0.04)    # Figs. 7-8


def t_grid(samples: int) -> np.ndarray:
    """Log-spaced T from 2 ms to 160 ms, with the paper's 2, 4 and 40 ms always in it [s]."""
    g = np.geomspace(T_MIN, T_MAX, max(int(samples), 2))
    g = np.round(g, 5)
    return np.unique(np.concatenate([g, PAPER_T]))


def run_one(law: str, T: float, duration: float = DURATION, band_req: float = BAND_REQ,
            series: bool = True) -> dict:
    """One closed-loop run of `law` at sample time T; per-joint steady-state figures."""
    sc = scenario(SCENARIOS[law], plant={'sample_time': T})
    c = sc.controller
    h = np.asarray(c['dsmc.h'], dtype=float)
    delta_a = np.asarray(c['dsmc.delta_a'], dtype=float)
    with np.errstate(all='ignore'):
        r = sc.simulate(duration=duration)
        n = r.q.shape[1]
        finite = bool(np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.u)))
        late = steady(r)
        e = (r.q - r.q_d)[late]
        s, eps = r.s[late], r.gain[late]
        eps_max = np.max(eps, axis=0)
        band17 = eps_max * T / (1.0 - h * T)
        band34 = T * (eps_max + delta_a) / (2.0 - h * T)
        t_max34 = 2.0 * band_req / (eps_max + h * band_req + delta_a)
        s0, s1, eps0 = s[:-1], s[1:], eps[:-1]
        resid = s1 - (1.0 - h * T) * s0 + T * eps0 * np.sign(s0)
        rho = rms(resid) / rms(T * eps0)
        viol27 = np.mean(s0 * (s1 - s0) >= 0.0, axis=0)
        out = {
            'law': law, 'T': float(T), 'n': n, 'finite': finite,
            'rms_error': rms(e), 'max_abs_error': np.max(np.abs(e), axis=0),
            'max_abs_s': np.max(np.abs(s), axis=0), 'eps_max': eps_max, 'band_eq17': band17,
            'band_eq34': band34, 't_max_eq34': t_max34, 'rho': rho, 'violates_27': viol27,
            'max_abs_torque': np.max(np.abs(r.u), axis=0),
            'euler_viscous_limit': _euler_viscous_limit(sc, r),
        }
    if not finite:
        for k in ('rms_error', 'max_abs_error', 'max_abs_s', 'eps_max', 'band_eq17', 'band_eq34',
                  't_max_eq34', 'rho', 'violates_27', 'max_abs_torque'):
            out[k] = np.full(n, np.nan)
    out['lost'] = (not finite) or bool(np.any(~(out['rho'] < 1.0)))
    if series:
        keep = np.all(np.isfinite(r.q), axis=1)
        out['series'] = {'t': r.t[keep], 'q': r.q[keep], 'q_d': r.q_d[keep], 's': r.s[keep]}
    return out


def _euler_viscous_limit(sc, r) -> np.ndarray:
    """2 min D_jj / F_v,j per joint over the run [s]: above it the Euler model (6) of the
    viscous pole, dq(k+1) = (1 - T F_v / D) dq(k) + ..., is unstable while the arm's is not.
    For reference only (coupling ignored); inf for a joint without viscous friction."""
    from ..core.params.tables import build_plant
    model = build_plant(sc.plant).model
    fv = np.asarray(model.friction.viscous, dtype=float)
    data = model.create_data()
    qs = r.q[::max(1, r.t.size // 200)]
    qs = qs[np.all(np.isfinite(qs), axis=1)]
    if qs.size == 0:
        return np.full(fv.size, np.nan)
    d_min = np.min([np.diag(model.inertia(q, data)) for q in qs], axis=0)
    with np.errstate(divide='ignore'):
        return np.where(fv > 0.0, 2.0 * d_min / fv, np.inf)


def _first_lost(runs: list[dict]):
    """(last T held before the first loss, first T lost) of runs sorted by T; None if absent."""
    held = None
    for r in runs:
        if r['lost']:
            return held, r['T']
        held = r['T']
    return held, None


def _crossing(T, y, level):
    """First T where y(T) reaches `level`, log-log interpolated; None if it never does."""
    T, y = np.asarray(T, float), np.asarray(y, float)
    for i in range(T.size):
        if np.isfinite(y[i]) and y[i] >= level:
            if i == 0 or not (np.isfinite(y[i - 1]) and y[i - 1] > 0):
                return float(T[i])
            f = (math.log(level) - math.log(y[i - 1])) / (math.log(y[i]) - math.log(y[i - 1]))
            return float(math.exp(math.log(T[i - 1]) + f * (math.log(T[i]) - math.log(T[i - 1]))))
    return None


def _slope(T, y, lo, hi):
    """Least-squares exponent of y ~ T^p over lo <= T <= hi."""
    T, y = np.asarray(T, float), np.asarray(y, float)
    k = (T >= lo - 1e-12) & (T <= hi + 1e-12) & np.isfinite(y) & (y > 0)
    if k.sum() < 2:
        return None
    return float(np.polyfit(np.log(T[k]), np.log(y[k]), 1)[0])


def run(samples: int | None = None, workers=None, scheduler=None, band_req: float = BAND_REQ,
        refine: int = REFINE, duration: float = DURATION, laws=LAWS, grid=None) -> dict:
    """The sweep (coarse grid of `samples` T values per law, or the T values `grid` [s], then
    `refine` T values inside each law's loss bracket); returns the study result (see `common`)."""
    grid = t_grid(samples or DEFAULT_SAMPLES) if grid is None else np.unique(np.asarray(grid))
    tasks = [dict(law=law, T=float(T), duration=duration, band_req=band_req)
             for law in laws for T in grid]
    coarse = run_many(run_one, tasks, workers=workers, scheduler=scheduler)
    for r in coarse:
        r['stage'] = 'coarse'
    fine_tasks = []
    for law in laws:
        held, lost = _first_lost([r for r in coarse if r['law'] == law])
        if held is not None and lost is not None and refine > 0:
            for T in np.geomspace(held, lost, refine + 2)[1:-1]:
                fine_tasks.append(dict(law=law, T=float(T), duration=duration, band_req=band_req,
                                       series=False))
    fine = run_many(run_one, fine_tasks, workers=workers, scheduler=scheduler)
    for r in fine:
        r['stage'] = 'refine'
    runs = sorted(coarse + fine, key=lambda r: (laws.index(r['law']), r['T']))

    findings, rows, series = {}, [], {}
    for law in laws:
        mine = [r for r in runs if r['law'] == law]
        T = np.array([r['T'] for r in mine])
        n = mine[0]['n']
        held, lost = _first_lost(mine)
        at_paper = {}
        for Tp in PAPER_T:
            r = next(r for r in mine if abs(r['T'] - Tp) < 1e-9)
            at_paper[f'{Tp:g}'] = {'rms_error': r['rms_error'], 'max_abs_s': r['max_abs_s'],
                                   'band_eq17': r['band_eq17'],
                                   's_over_band17': r['max_abs_s'] / r['band_eq17'],
                                   'rho': r['rho'], 'violates_27': r['violates_27']}
        s_max = np.array([r['max_abs_s'] for r in mine])
        b17 = np.array([r['band_eq17'] for r in mine])
        b34 = np.array([r['band_eq34'] for r in mine])
        err = np.array([r['rms_error'] for r in mine])
        ok = np.array([not r['lost'] for r in mine])
        lo, hi = PAPER_RANGE
        t_max34 = [_crossing(T, b34[:, j], band_req) for j in range(n)]
        t_req = [_crossing(T, s_max[:, j], band_req) for j in range(n)]
        findings[law] = {
            'T_held': held, 'T_lost': lost,
            'lost_within_paper_range': bool(lost is not None and lost <= PAPER_RANGE[1] + 1e-12),
            'at_paper_T': at_paper,
            'exponent_max_abs_s': [_slope(T[ok], s_max[ok, j], lo, hi) for j in range(n)],
            'exponent_band_eq17': [_slope(T[ok], b17[ok, j], lo, hi) for j in range(n)],
            'exponent_rms_error': [_slope(T[ok], err[ok, j], lo, hi) for j in range(n)],
            't_max_eq34_per_joint': t_max34,
            't_max_eq34': min((x for x in t_max34 if x is not None), default=None),
            't_measured_band_req_per_joint': t_req,
            't_measured_band_req': min((x for x in t_req if x is not None), default=None),
            'euler_viscous_limit_per_joint': mine[0]['euler_viscous_limit'],
        }
        for r in mine:
            for j in range(n):
                rows.append({'law': law, 'T': r['T'], 'stage': r['stage'], 'joint': j + 1,
                             **{k: r[k][j] for k in ('rms_error', 'max_abs_error', 'max_abs_s',
                                                     'eps_max', 'band_eq17', 'band_eq34',
                                                     't_max_eq34', 'rho', 'violates_27',
                                                     'max_abs_torque')},
                             'lost': r['lost']})
        _, lost_coarse = _first_lost([r for r in mine if r['stage'] == 'coarse'])
        keep_T = list(SERIES_T) + ([lost_coarse] if lost_coarse is not None else [])
        series[law] = {'runs': {r['T']: r['series'] for r in mine if 'series' in r
                                and any(abs(r['T'] - x) < 1e-12 for x in keep_T)},
                       'lost': lost_coarse}
    series['_runs'] = {law: [{k: r[k] for k in ('T', 'rms_error', 'max_abs_error', 'max_abs_s',
                                                 'band_eq17', 'band_eq34', 'rho', 'lost')}
                             for r in runs if r['law'] == law] for law in laws}
    return {'study': NAME,
            'settings': {'laws': list(laws), 'scenarios': [SCENARIOS[x] for x in laws],
                         'T_grid': grid, 'refine': refine, 'duration': duration,
                         'steady_state_from': STEADY_STATE_FROM, 'band_req': band_req,
                         'loss_criterion': 'rms(r)/rms(T eps) >= 1 on some joint in the steady '
                                           'state, r(k) = s(k+1) - (1 - hT) s(k) + T eps(k) '
                                           'sgn s(k) (Gao reaching-law residual), or divergence'},
            'findings': findings, 'rows': rows, 'series': series}


def plot(result: dict, out_dir):
    from .figures import plot_sampling_study
    return plot_sampling_study(result, out_dir)
