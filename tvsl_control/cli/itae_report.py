"""itae_report: offline evaluation of a bag -- ITAE per joint (eq. 11), constraint checks, plots.

    itae_report BAG [--json FILE] [--plot DIR] [--motion N] [--overwrite]
                    [--params-file SCENARIO.yaml] [--v-max V1,V2] [--a-max A1,A2] [--c-f C1,C2]
                    [--window S]

Motions are the unit of the report: a motion starts at the first answered state, at each
``smc_controller/motion`` message (the controller's motion starts: a new target set live, a
restarted plant), where stamps go back (a restarted plant), and, in a bag without the motion
topic, where the reference jumps (a new target); see tvsl_control.join. One row block per
motion (start stamp, e(0), the design, ITAE vs eq. (12), peaks, verdicts); --motion N (1-based)
reports that motion alone. --json holds the single-motion document for one motion (or with
--motion), else ``{"motions": [{...the single-motion keys..., "start": ...}, ...]}``.

t is measured from each motion's start. Limits for the
verdicts come from --v-max/--a-max, or from the smc_controller section of --params-file; with
c_f known the report also gives paper 000's closed-form ITAE (eq. 12) over the same horizon
(--c-f without any limit is refused: the design needs them). With ``--json -`` stdout is the
JSON document alone and the table goes to stderr.

Outputs: FILE and DIR (with its parents) are created; DIR receives the fixed names of
``PLOT_FILES`` only (nothing named after the bag's contents). An existing FILE or plot is not
replaced unless --overwrite: the report then writes nothing and exits 2. A bag that cannot be
read (missing, empty, corrupt) is a one-line error and exit 2; a bag cut short by a crash is
read up to its last complete chunk.

The bag is streamed (read, joined and evaluated window by window): memory holds one reader
window, the rows not yet final (about 2 s of log time) and a few numbers per motion, whatever
the bag's length.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from ..core.sim.metrics import ACCELERATION_WINDOW
from ..envelope import Envelopes
from ..join import SLIDING, join_bag
from ..report import Limits, ReportError, format_motions, report_motions, summarize_bag
from .pipes import say

#: What --plot DIR receives (plots.plot_series' names; a figure without data is skipped). The
#: figures are drawn from a min/max envelope per pixel column (tvsl_control.envelope): a
#: second streamed pass over the bag, in memory that does not grow with it. Several motions
#: (no --motion) are drawn end to end, their starts marked.
PLOT_FILES = ('positions.png', 'errors.png', 'velocities.png', 'accelerations.png',
              'torques.png', 'sliding.png')


def _floats(text):
    try:
        return [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a comma-separated list of numbers')


def _scenario(args):
    # imported here: the scenario loader pulls in Pinocchio, which a report without
    # --params-file does not need (~0.1 s of the start-up)
    from ..core.sim.scenario import load_scenario
    return load_scenario(args.params_file)


C_F_NEEDS_LIMITS = ('--c-f gives the design and eq. (12) only with the limits it is designed '
                    'under: add --v-max and/or --a-max (or --params-file)')


def limits_from(args, n: int) -> Limits | None:
    v = a = cf = None
    if args.params_file:
        ctl = _scenario(args).controller
        if str(ctl.get('law', 'tvsl')).startswith('tvsl'):
            v, a, cf = ctl.get('tvsl.v_max'), ctl.get('tvsl.a_max'), ctl.get('tvsl.c_f')
            if v is not None and len(v) == 0:  # empty: the URDF's velocity limits, as the law
                from ..core.params.tables import controller_model
                from ..core.dynamics.joint_view import joint_limits
                v = joint_limits(controller_model(ctl)).velocity.tolist()
    v = args.v_max or v
    a = args.a_max or a
    cf = args.c_f or cf
    if v is None and a is None:
        if args.c_f:
            raise ReportError(C_F_NEEDS_LIMITS)  # a --params-file without them
        return None
    full = lambda x: np.broadcast_to(np.asarray(x if x is not None else [np.inf], float), (n,))
    return Limits(full(v), full(a), None if cf is None else full(cf))


def prismatic_joints(args, names) -> list[bool]:
    """Which joints are prismatic, from the controller's model in --params-file (else none)."""
    if not args.params_file:
        return []
    try:
        from ..core.dynamics.load import load_model
        model = load_model(str(_scenario(args).controller.get('model', 'planar_2dof')))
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


def _text_stream(args):
    """Where the table and the 'wrote' lines go: stderr when the JSON is stdout ('--json -'),
    so that stdout is the JSON document alone."""
    return sys.stderr if args.json == '-' else sys.stdout


def _write_outputs(args, doc, run, limits, existing) -> None:
    if args.json:
        text = json.dumps(doc, indent=2, default=float)
        if args.json == '-':
            say(text)
        else:
            path = Path(args.json)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
            tmp.write_text(text + '\n')
            os.replace(tmp, path)  # replaces a symlink itself, never what it points to
    if args.plot:
        from ..plots import plot_series
        for p in existing:
            if p.suffix == '.png' and (p.is_symlink() or p.is_file()):
                p.unlink()  # --overwrite: the figure is written anew, not through a link
        one = len(run.motions) == 1
        starts = [] if one else [run.offsets[m.index] for m in run.motions]
        for p in plot_series(run.arrays(), run.names, args.plot, limits,
                             prismatic=prismatic_joints(args, run.names),
                             e0=run.motions[0].e0 if one else None, starts=starts):
            say(f'wrote {p}', _text_stream(args))


def _naming(bag, exc) -> str:
    """`exc` prefixed with the bag's path, unless its message starts with it already (the
    reader's errors name the file they are about)."""
    msg, path = str(exc), os.fspath(bag)
    names = {path, path.rstrip('/'), os.path.basename(path.rstrip('/'))} - {''}
    return msg if any(msg.startswith(f'{n}:') for n in names) else f'{path}: {msg}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='itae_report', description=__doc__.split('\n')[0])
    ap.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or an .mcap file')
    ap.add_argument('--json', metavar='FILE',
                    help="write the report as JSON ('-': stdout, the table then goes to stderr)")
    ap.add_argument('--plot', metavar='DIR', help='write PNG figures into DIR')
    ap.add_argument('--overwrite', action='store_true',
                    help='replace an existing --json FILE or figures in --plot DIR')
    ap.add_argument('--params-file', metavar='YAML', help='scenario file for limits and c_f')
    ap.add_argument('--v-max', type=_floats)
    ap.add_argument('--a-max', type=_floats)
    ap.add_argument('--c-f', type=_floats)
    ap.add_argument('--window', type=float, default=ACCELERATION_WINDOW,
                    help='acceleration window [s] (default 0.02)')
    ap.add_argument('--motion', type=int, metavar='N',
                    help='report (and plot) only the N-th motion of the bag (1-based)')
    args = ap.parse_args(argv)
    if args.c_f and not (args.v_max or args.a_max or args.params_file):
        ap.error(C_F_NEEDS_LIMITS)  # before the bag is read
    existing = _existing_outputs(args)
    if existing and not args.overwrite:
        print(f'itae_report: {", ".join(map(str, existing))} already '
              f'exist{"s" if len(existing) == 1 else ""}; pass --overwrite to replace',
              file=sys.stderr)
        return 2
    try:
        motions = summarize_bag(args.bag, window=args.window)
        total = len(motions)
        if args.motion is not None:
            if not 1 <= args.motion <= len(motions):
                raise ReportError(f'--motion {args.motion}: the bag holds {len(motions)} '
                                  f'motion{"s" if len(motions) != 1 else ""} (1 to '
                                  f'{len(motions)})')
            motions = [motions[args.motion - 1]]
        limits = limits_from(args, len(motions[0].names))
        doc = report_motions(motions, limits)
        run = None
        if args.plot:             # a second pass: envelopes on the time axis now known
            picked = [m.index for m in motions]
            run = join_bag(args.bag, Envelopes(
                picked, [m.metrics.duration for m in motions], [m.samples for m in motions],
                window=args.window), sliding=SLIDING)
            run.motions = motions
    except (ReportError, ValueError, OSError) as exc:     # ScenarioError is a ValueError
        print(f'itae_report: {_naming(args.bag, exc)}', file=sys.stderr)
        return 2
    say(format_motions(doc, total), _text_stream(args))
    try:
        _write_outputs(args, doc, run, limits, existing)
    except OSError as exc:
        print(f'itae_report: cannot write the output: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
