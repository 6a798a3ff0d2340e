"""tvsl_study: the studies of tvsl_control.studies -- PNG figures, CSV and JSON of the numbers.

    tvsl_study {sampling,fixed-line,landscape,robustness,chattering,delay,all}
               [--out DIR] [--samples N] [--workers N] [--scheduler ADDRESS] [--overwrite]

Each study writes DIR/NAME.json (settings, findings, rows), DIR/NAME.csv (one row per run and
joint) and its figures DIR/*.png; existing outputs are not replaced without --overwrite.
--samples sets the size of the chosen study (T values, e(0) scales, A values, Monte Carlo
draws per law, boundary widths; with `all`, of every study). Runs use every core by default
(--workers 1: serially in this process) or, with --scheduler, a Dask distributed cluster
(e.g. tcp://127.0.0.1:8786; its workers must be able to import tvsl_control).
"""
from __future__ import annotations

import argparse
import sys
import time

from ..studies import STUDIES, study_module
from ..studies.common import StudyError, check_writable, write_outputs


def _positive(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if v < 1:
        raise argparse.ArgumentTypeError(f'{v} must be >= 1')
    return v


def _headline(name: str, result: dict) -> str:
    """One line of the study's main numbers for the terminal."""
    f = result['findings']
    ms = lambda x: 'none' if x is None else f'{x * 1e3:.1f} ms'
    if name == 'sampling':
        return '; '.join(f"{law}: QSM held to {ms(f[law]['T_held'])}, lost from "
                         f"{ms(f[law]['T_lost'])}, T_max eq.34 = {ms(f[law]['t_max_eq34'])}"
                         for law in result['settings']['laws'])
    if name == 'fixed_line':
        p = f['itae_vs_tvsl_discrete_percent']
        return 'ITAE vs TVSL discrete [%]: ' + '; '.join(
            f"{law} {' / '.join(f'{x:+.1f}' for x in v)}" for law, v in p.items()
            if law != 'tvsl_discrete')
    if name == 'landscape':
        return '; '.join(f"{law}: max |closed loop / eq.12 - 1| = "
                         f"{100 * f[law]['max_abs_deviation_from_eq12']:.3g} %"
                         for law in result['settings']['laws'])
    if name == 'robustness':
        med = lambda law: ' / '.join(format(x['median'], '.3g')
                                     for x in f[law]['summary']['itae'])
        return '; '.join(f"{law}: median ITAE {med(law)}, "
                         f"{f[law]['diverged']}/{f[law]['runs']} diverged"
                         for law in result['settings']['laws'])
    if name == 'chattering':
        out = []
        for law in result['settings']['laws']:
            c = f[law]['first_delta_10x_less_chattering']
            out.append(f"{law}: 10x less chattering from delta = {c['delta']:g} rad/s "
                       f"(error x {' / '.join(f'{x:.2g}' for x in c['error_vs_sign'])})"
                       if c else f'{law}: no delta cuts chattering 10x')
        return '; '.join(out)
    if name == 'delay':
        out = []
        for law in result['settings']['laws']:
            rng = [f"d={d}: {'/'.join(f'{k:g}' for k in v['kappa_stable']) if v['kappa_stable'] else 'none'}"
                   for d, v in f[law].items()]
            out.append(f"{law} stable D^/D {', '.join(rng)}")
        return '; '.join(out)
    return ''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tvsl_study', description=__doc__.split('\n')[0])
    ap.add_argument('study', choices=list(STUDIES) + ['all'])
    ap.add_argument('--out', default='out/studies', metavar='DIR',
                    help='output directory (default out/studies)')
    ap.add_argument('--samples', type=_positive, metavar='N',
                    help="size of the study (default: each study's own)")
    ap.add_argument('--workers', type=_positive, metavar='N',
                    help='local worker processes (default: every core; 1: serial)')
    ap.add_argument('--scheduler', metavar='ADDRESS',
                    help='Dask distributed scheduler address, e.g. tcp://127.0.0.1:8786')
    ap.add_argument('--overwrite', action='store_true', help='replace existing outputs')
    args = ap.parse_args(argv)
    names = list(STUDIES) if args.study == 'all' else [args.study]
    modules = [study_module(n) for n in names]
    try:
        check_writable(modules, args.out, args.overwrite)  # before any work is done
    except StudyError as exc:
        print(f'tvsl_study: {exc}', file=sys.stderr)
        return 2
    where = f'Dask at {args.scheduler}' if args.scheduler else (
        f'{args.workers} worker(s)' if args.workers else 'every core')
    for mod in modules:
        t0 = time.perf_counter()
        try:
            result = mod.run(samples=args.samples, workers=args.workers,
                             scheduler=args.scheduler)
            paths = write_outputs(mod, result, args.out, overwrite=True)
        except (StudyError, OSError, ValueError) as exc:
            print(f'tvsl_study: {mod.NAME}: {exc}', file=sys.stderr)
            return 2
        dt = time.perf_counter() - t0
        print(f'{mod.NAME}: {dt:.1f} s on {where}; {_headline(mod.NAME, result)}')
        for p in paths:
            print(f'  wrote {p}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
