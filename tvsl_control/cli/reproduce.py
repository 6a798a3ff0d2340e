"""Reproduce the papers in-process: paper 000's example table and T sweep, paper 001's section 5.

    python -m tvsl_control.cli.reproduce paper000 [--sweep] [--json FILE]
    python -m tvsl_control.cli.reproduce paper001 [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..core.design import tvsl_lines
from ..core.design.dsmc_band import quasi_sliding_band
from ..core.sim.scenario import load_scenario

HORIZON = 6.0  # [s] simulated; eq. (12) is truncated at the same horizon


def paper000_rows(law: str, T: float = 0.002, horizon: float = HORIZON) -> list[dict]:
    """Per joint: A, t_f, ITAE closed form vs measured, peaks and their ratios to the limits."""
    sc = load_scenario('paper000').with_overrides(plant={'sample_time': T},
                                                  controller={'sample_time': T, 'law': law})
    r = sc.simulate(duration=horizon, substeps=1 if T < 1e-3 else None)
    m = r.metrics()
    c = sc.controller
    e0 = r.q[0] - r.q_d[0]
    rows = []
    for i, d in enumerate(tvsl_lines.design_lines(e0, c['tvsl.v_max'], c['tvsl.a_max'], c['tvsl.c_f'])):
        j_cf = tvsl_lines.itae(d.A, d.e0, d.c_f, horizon=horizon)
        rows.append({'law': law, 'T': T, 'joint': i + 1, 'A': d.A, 't_f': d.t_f,
                     'branch': d.branch, 'itae_closed_form': j_cf, 'itae': float(m.itae[i]),
                     'itae_ratio': float(m.itae[i] / j_cf),
                     'max_abs_velocity': float(m.max_abs_velocity[i]),
                     'velocity_ratio': float(m.max_abs_velocity[i] / d.v_max),
                     'max_abs_acceleration': float(m.max_abs_acceleration[i]),
                     'acceleration_ratio': float(m.max_abs_acceleration[i] / d.a_max),
                     'largest_rise': float(m.largest_rise[i])})
    return rows


def format_paper000(rows: list[dict]) -> str:
    head = (f'{"law":<14}{"T [ms]":>7}{"joint":>6}{"A":>8}{"t_f":>8}{"J eq.12":>9}{"J meas":>9}'
            f'{"ratio":>8}{"max|de|":>9}{"/v_max":>7}{"max|dde|":>9}{"/a_max":>7}{"rise |e|":>10}')
    out = [head]
    for r in rows:
        out.append(f'{r["law"]:<14}{r["T"] * 1e3:>7.1f}{r["joint"]:>6}{r["A"]:>8.4f}'
                   f'{r["t_f"]:>8.4f}{r["itae_closed_form"]:>9.4f}{r["itae"]:>9.4f}'
                   f'{r["itae_ratio"]:>8.4f}{r["max_abs_velocity"]:>9.4f}'
                   f'{r["velocity_ratio"]:>7.3f}{r["max_abs_acceleration"]:>9.4f}'
                   f'{r["acceleration_ratio"]:>7.3f}{r["largest_rise"]:>10.2e}')
    out.append(f'(horizon {HORIZON:g} s; max|dde| = mean over 20 ms windows; rise = largest '
               'increase of |e| over any earlier sample)')
    return '\n'.join(out)


def paper001_rows(T_values=(0.002, 0.004, 0.04), duration: float = 10.0) -> list[dict]:
    """DLSMC vs DTSMC on paper 001's SCARA: tracking after the transient, band, torques."""
    rows = []
    for name in ('paper001_dlsmc', 'paper001_dtsmc'):
        for T in T_values:
            sc = load_scenario(name).with_overrides(plant={'sample_time': T},
                                                    controller={'sample_time': T})
            r = sc.simulate(duration=duration)
            late = r.t > 3.0
            e = r.q - r.q_d
            band = quasi_sliding_band(np.max(r.gain[late], axis=0), 2.0, T)
            rows.append({'law': name.split('_')[1], 'T': T,
                         'rms_error_late': np.sqrt(np.mean(e[late] ** 2, axis=0)).tolist(),
                         'max_abs_error_late': np.max(np.abs(e[late]), axis=0).tolist(),
                         'max_abs_s_late': np.max(np.abs(r.s[late]), axis=0).tolist(),
                         'band_eq17': band.tolist(),
                         'max_abs_torque': np.max(np.abs(r.u), axis=0).tolist(),
                         'chattering': np.sum(np.abs(np.diff(r.u, axis=0)), axis=0).tolist()})
    return rows


def format_paper001(rows: list[dict]) -> str:
    f3 = lambda v, fmt: ' '.join(format(x, fmt) for x in v)
    out = [f'{"law":<6}{"T [s]":>7}  {"rms e (t>3s), joints 1-3":<30}{"max|s| (t>3s)":<27}'
           f'{"band eq.17":<27}{"max|u|":<24}']
    for r in rows:
        out.append(f'{r["law"]:<6}{r["T"]:>7.3f}  {f3(r["rms_error_late"], ".2e"):<30}'
                   f'{f3(r["max_abs_s_late"], ".2e"):<27}{f3(r["band_eq17"], ".2e"):<27}'
                   f'{f3(r["max_abs_torque"], ".1f"):<24}')
    return '\n'.join(line.rstrip() for line in out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='reproduce', description=__doc__.split('\n')[0])
    ap.add_argument('paper', choices=('paper000', 'paper001'))
    ap.add_argument('--sweep', action='store_true', help='paper000: law (5) at T = 2, 0.5, 0.1 ms')
    ap.add_argument('--json', metavar='FILE')
    args = ap.parse_args(argv)
    if args.paper == 'paper000':
        rows = paper000_rows('tvsl') + paper000_rows('tvsl_discrete')
        if args.sweep:
            rows += paper000_rows('tvsl', 5e-4) + paper000_rows('tvsl', 1e-4)
        print(format_paper000(rows))
    else:
        rows = paper001_rows()
        print(format_paper001(rows))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
