"""itae_report: offline evaluation of a bag -- ITAE per joint (eq. 11), constraint checks, plots.

    itae_report BAG [--json FILE] [--plot DIR] [--overwrite] [--params-file SCENARIO.yaml]
                    [--v-max V1,V2] [--a-max A1,A2] [--c-f C1,C2] [--window S]

t is measured from the motion start (the first state smc_controller answered). Limits for the
verdicts come from --v-max/--a-max, or from the smc_controller section of --params-file; with
c_f known the report also gives paper 000's closed-form ITAE (eq. 12) over the same horizon.

Outputs: FILE and DIR (with its parents) are created; DIR receives the fixed names of
``PLOT_FILES`` only (nothing named after the bag's contents). An existing FILE or plot is not
replaced unless --overwrite: the report then writes nothing and exits 2. A bag that cannot be
read (missing, empty, corrupt) is a one-line error and exit 2; a bag cut short by a crash is
read up to its last complete chunk.

Without --plot the bag is streamed (read, joined and evaluated window by window), so a bag of
hours takes about 0.2 GB; with --plot the whole run is held in memory for the figures
(about 2.5 GB for a 1-hour 1 kHz bag).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from ..bag.reader import read_bag
from ..core.metrics import ACCELERATION_WINDOW
from ..core.scenario import ScenarioError, load_scenario
from ..report import Limits, ReportError, format_table, report, run_from_bag, summarize_bag

#: What --plot DIR receives (plots.plot_run's names; a figure without data is skipped).
PLOT_FILES = ('positions.png', 'errors.png', 'velocities.png', 'accelerations.png',
              'torques.png', 'sliding.png')


def _floats(text):
    try:
        return [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a comma-separated list of numbers')


def limits_from(args, n: int) -> Limits | None:
    v = a = cf = None
    if args.params_file:
        ctl = load_scenario(args.params_file).controller
        if str(ctl.get('law', 'tvsl')).startswith('tvsl'):
            v, a, cf = ctl.get('tvsl.v_max'), ctl.get('tvsl.a_max'), ctl.get('tvsl.c_f')
            if v is not None and len(v) == 0:  # empty: the URDF's velocity limits, as the law
                from ..core.params import controller_model
                from ..core.reduced import joint_limits
                v = joint_limits(controller_model(ctl)).velocity.tolist()
    v = args.v_max or v
    a = args.a_max or a
    cf = args.c_f or cf
    if v is None and a is None:
        return None
    full = lambda x: np.broadcast_to(np.asarray(x if x is not None else [np.inf], float), (n,))
    return Limits(full(v), full(a), None if cf is None else full(cf))


def prismatic_joints(args, names) -> list[bool]:
    """Which joints are prismatic, from the controller's model in --params-file (else none)."""
    if not args.params_file:
        return []
    try:
        from ..core.model import load_model
        model = load_model(str(load_scenario(args.params_file).controller.get('model',
                                                                              'planar_2dof')))
    except ValueError:
        return []
    kinds = dict(zip(model.joint_names, model.joint_types))
    return [kinds.get(nm, '') == 'prismatic' for nm in names]


def _existing_outputs(args) -> list:
    # lexists: a dangling symlink counts as existing (writing would follow it elsewhere)
    out = []
    if args.json and args.json != '-' and os.path.lexists(args.json):
        out.append(Path(args.json))
    if args.plot:
        out += [p for p in (Path(args.plot) / name for name in PLOT_FILES)
                if os.path.lexists(p)]
    return out


def _write_outputs(args, doc, run, limits, existing) -> None:
    if args.json:
        text = json.dumps(doc, indent=2, default=float)
        if args.json == '-':
            print(text)
        else:
            path = Path(args.json)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
            tmp.write_text(text + '\n')
            os.replace(tmp, path)  # replaces a symlink itself, never what it points to
    if args.plot:
        from ..plots import plot_run
        for p in existing:
            if p.suffix == '.png' and (p.is_symlink() or p.is_file()):
                p.unlink()  # --overwrite: the figure is written anew, not through a link
        for p in plot_run(run, args.plot, limits, prismatic=prismatic_joints(args, run.names)):
            print(f'wrote {p}')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='itae_report', description=__doc__.split('\n')[0])
    ap.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or an .mcap file')
    ap.add_argument('--json', metavar='FILE', help="write the report as JSON ('-': stdout)")
    ap.add_argument('--plot', metavar='DIR', help='write PNG figures into DIR')
    ap.add_argument('--overwrite', action='store_true',
                    help='replace an existing --json FILE or figures in --plot DIR')
    ap.add_argument('--params-file', metavar='YAML', help='scenario file for limits and c_f')
    ap.add_argument('--v-max', type=_floats)
    ap.add_argument('--a-max', type=_floats)
    ap.add_argument('--c-f', type=_floats)
    ap.add_argument('--window', type=float, default=ACCELERATION_WINDOW,
                    help='acceleration window [s] (default 0.02)')
    args = ap.parse_args(argv)
    existing = _existing_outputs(args)
    if existing and not args.overwrite:
        print(f'itae_report: {", ".join(map(str, existing))} already '
              f'exist{"s" if len(existing) == 1 else ""}; pass --overwrite to replace',
              file=sys.stderr)
        return 2
    try:
        if args.plot:             # the figures need the whole run in memory
            with read_bag(args.bag) as bag:
                run = run_from_bag(bag)
        else:                     # the numbers alone: streamed, memory bounded by a window
            run = summarize_bag(args.bag, window=args.window)
        limits = limits_from(args, len(run.names))
        doc = report(run, limits, window=args.window)
    except (ReportError, ScenarioError, ValueError, OSError) as exc:
        print(f'itae_report: {args.bag}: {exc}', file=sys.stderr)
        return 2
    print(format_table(doc))
    try:
        _write_outputs(args, doc, run, limits, existing)
    except OSError as exc:
        print(f'itae_report: cannot write the output: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
