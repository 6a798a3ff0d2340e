"""ITAE landscape of paper 000: J(A) of eq. (12) against A, the limits, A_opt, closed-loop points.

Per joint of paper 000's example: the closed form J(A) (eq. 12, integrated to the run's horizon
H so it is what a run of length H measures; the infinite-horizon curve is drawn as well), the
constraint boundaries -- A_v, the largest A whose peak velocity (eqs. 8/10) stays within v_max,
and A_a = a_max / |e(0)| (section 3.2) -- and A_opt = min(A_v, A_a) of eqs. (14)-(23).

Closed-loop points: the arm is run with lines of prescribed rates A (a grid around A_opt, both
joints at the same multiple of their A_opt) under the discrete TVSL law and under law (5) as
printed. A prescribed A is obtained through the public parameters: with v_max huge and
a_max = A |e(0)| the design of section 3 returns exactly A (its acceleration branch, eq. 19);
the limits of the example are only used to judge the runs (max |de| / v_max, max |dde| / a_max).

Torque boundary (core/design/torque.py): the peak torque of the designed motion (RNEA along
eqs. 7-10 with the controller's model) for both joints at the same multiple k of A_opt, and
A_tau = k_tau A_opt, the largest multiple whose torque stays within `EFFORT_LIMITS` -- the
torque-feasible design's rule (one common factor). Paper 000 has no torque limit and the
planar URDF's 50 N m binds only beyond 20 A_opt, so the study draws the boundary for limits
that bind inside the drawn range; each run also records its measured max |u| / limit.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.design import tvsl_lines
from ..core.design import torque as td
from ..core.params.tables import controller_model
from .common import scenario
from .runner import run_many

NAME = 'landscape'
FIGURES = ('landscape.png',)
LAWS = ('tvsl_discrete', 'tvsl')
DEFAULT_SAMPLES = 9         # A values per joint (multiples of A_opt, log-spaced)
MULTIPLE_RANGE = (0.1, 10.0)
DURATION = 10.0             # [s] the horizon H
HUGE_V = 1e9                # [rad/s] "no velocity limit" for the prescribed-rate runs
EFFORT_LIMITS = (20.0, 5.0)  # [N m] torque limits of the boundary (module docstring)
CURVE_MULTIPLES = (0.05, 20.0)  # range of the closed-form curves, multiples of A_opt
TORQUE_CURVE_SAMPLES = 60   # multiples on the peak-torque curve (smooth in k)


def limits(e0, v_max, a_max, c_f) -> list[dict]:
    """Per joint: A_v, A_a, A_opt (and its branch) of paper 000 section 3."""
    out = []
    for i in range(len(e0)):
        E = abs(e0[i])
        a_v = tvsl_lines.design_line(e0[i], v_max[i], math.inf, c_f[i]).A  # velocity-only problem
        a_a = a_max[i] / E
        d = tvsl_lines.design_line(e0[i], v_max[i], a_max[i], c_f[i])
        out.append({'A_v': a_v, 'A_a': a_a, 'A_opt': d.A, 'branch': d.branch,
                    'itae_opt': d.itae, 'e0': float(e0[i]), 'c_f': float(c_f[i]),
                    'v_max': float(v_max[i]), 'a_max': float(a_max[i])})
    return out


def torque_boundary(lim: list[dict], q_d, effort_limits=EFFORT_LIMITS) -> dict:
    """k_tau (largest common multiple of A_opt within `effort_limits`), its binding joint, and
    the peak torque per joint on a grid of multiples; adds 'A_tau' and 'effort_limit' to `lim`."""
    model = controller_model(_example()[0].controller)
    lines = [tvsl_lines.design_line(L['e0'], L['v_max'], L['a_max'], L['c_f']) for L in lim]
    k_tau, binding = td.largest_scale(model, lines, q_d, effort_limits,
                                      upper=CURVE_MULTIPLES[1])
    for L, d, e in zip(lim, lines, effort_limits):
        L.update(A_tau=k_tau * d.A, effort_limit=float(e))
    ks = np.geomspace(*CURVE_MULTIPLES, TORQUE_CURVE_SAMPLES)
    peaks = np.array([td.peak_torques(model, td.scaled_lines(lines, k), q_d)[0] for k in ks])
    return {'multiple': k_tau, 'binding_joint': None if binding is None else binding + 1,
            'multiples': ks, 'peak_torque': peaks}


def _example():
    sc = scenario('paper000')
    c = sc.controller
    q_d = np.asarray(c['target_positions'], dtype=float)
    e0 = np.asarray(sc.plant['initial_positions'], dtype=float) - q_d
    b = lambda k: np.broadcast_to(np.asarray(c[k], float), e0.shape).copy()
    return sc, e0, b('tvsl.v_max'), b('tvsl.a_max'), b('tvsl.c_f')


def run_one(law: str, A, duration: float = DURATION) -> dict:
    """Paper 000's motion with lines of rates A (one per joint) under `law`."""
    sc, e0, v_max, a_max, c_f = _example()
    A = np.asarray(A, dtype=float)
    r = sc.with_overrides(controller={'law': law, 'tvsl.v_max': [HUGE_V] * e0.size,
                                      'tvsl.a_max': (A * np.abs(e0)).tolist()}
                          ).simulate(duration=duration)
    m = r.metrics()
    J = np.array([tvsl_lines.itae(A[i], e0[i], c_f[i], horizon=duration) for i in range(e0.size)])
    return {'law': law, 'A': A, 'itae': m.itae, 'itae_eq12': J,
            'torque_ratio': np.abs(r.u).max(axis=0) / np.asarray(EFFORT_LIMITS),
            'velocity_ratio': m.max_abs_velocity / v_max,
            'acceleration_ratio': m.max_abs_acceleration / a_max,
            'largest_rise': m.largest_rise}


def multiples(samples: int) -> np.ndarray:
    g = np.geomspace(*MULTIPLE_RANGE, max(int(samples), 2))
    return np.unique(np.concatenate([np.round(g, 6), [1.0]]))


def run(samples: int | None = None, workers=None, scheduler=None, duration: float = DURATION,
        laws=LAWS) -> dict:
    """Closed-loop ITAE on J(A) for `samples` multiples of A_opt per law; the study result."""
    _, e0, v_max, a_max, c_f = _example()
    lim = limits(e0, v_max, a_max, c_f)
    a_opt = np.array([x['A_opt'] for x in lim])
    mult = multiples(samples or DEFAULT_SAMPLES)
    grid = [(law, float(k)) for law in laws for k in mult]
    tasks = [dict(law=law, A=(k * a_opt).tolist(), duration=duration) for law, k in grid]
    runs = run_many(run_one, tasks, workers=workers, scheduler=scheduler)
    n = e0.size
    rows = []
    for r, (_, k) in zip(runs, grid):
        for j in range(n):
            rows.append({'law': r['law'], 'joint': j + 1, 'A_multiple': k, 'A': r['A'][j],
                         'itae': r['itae'][j], 'itae_eq12': r['itae_eq12'][j],
                         'ratio': r['itae'][j] / r['itae_eq12'][j],
                         'feasible_by_design': bool(r['A'][j] <= a_opt[j] * (1 + 1e-9)),
                         'velocity_ratio': r['velocity_ratio'][j],
                         'acceleration_ratio': r['acceleration_ratio'][j],
                         'torque_ratio': r['torque_ratio'][j],
                         'largest_rise': r['largest_rise'][j]})
    q_d = np.asarray(scenario('paper000').controller['target_positions'], dtype=float)
    torque = torque_boundary(lim, q_d)
    findings = {'limits': lim, 'torque_boundary': {k: torque[k] for k in
                                                   ('multiple', 'binding_joint')}}
    for law in laws:
        mine = [x for x in rows if x['law'] == law]
        dev = [abs(x['ratio'] - 1.0) for x in mine]
        at_opt = [x for x in mine if x['A_multiple'] == 1.0]
        findings[law] = {
            'max_abs_deviation_from_eq12': max(dev),
            'ratio_at_A_opt': [x['ratio'] for x in at_opt],
            'itae_at_A_opt': [x['itae'] for x in at_opt],
            # do the measured peaks cross the limits where the design says?
            'limits_met_iff_feasible': all(
                ((x['velocity_ratio'] <= 1.01 and x['acceleration_ratio'] <= 1.02)
                 == x['feasible_by_design']) for x in mine),
        }
    # dense closed-form curves for the figure
    curves = []
    for i in range(n):
        A = np.geomspace(a_opt[i] * CURVE_MULTIPLES[0], a_opt[i] * CURVE_MULTIPLES[1], 300)
        curves.append({'A': A,
                       'J_H': np.array([tvsl_lines.itae(a, e0[i], c_f[i], horizon=duration) for a in A]),
                       'J_inf': np.array([tvsl_lines.itae(a, e0[i], c_f[i]) for a in A]),
                       'peak_velocity': np.array([tvsl_lines.peak_velocity(a, e0[i], c_f[i]) for a in A]),
                       'peak_acceleration': A * abs(e0[i]),
                       'A_torque': torque['multiples'] * a_opt[i],
                       'peak_torque': torque['peak_torque'][:, i]})
    return {'study': NAME,
            'settings': {'scenario': 'paper000', 'laws': list(laws), 'duration': duration,
                         'A_multiples': mult},
            'findings': findings, 'rows': rows, 'series': {'curves': curves}}


def plot(result: dict, out_dir):
    from .figures import plot_landscape_study
    return plot_landscape_study(result, out_dir)
