"""tvsl_design: paper 000 section 3 -- optimal A_i, t_f,i, J_i for given e_i(0), v_max, a_max, c_f.

    tvsl_design --e0 3.14159,1.0472 --v-max 2 --a-max 4 --c-f 1,2 [--json]
    tvsl_design --model NAME|URDF --q0 ... --target ... [--v-max ...] [--a-max ...] --c-f ...
                [--effort-limits ...] [--json]

A scalar applies to all joints; 'inf' drops a limit (sections 3.1 / 3.2 alone). The --model
form designs one motion of that arm with its torque limit as a third constraint
(core/torque_design.py): --v-max defaults to the URDF's velocity limits, --a-max to none,
--effort-limits to the URDF's effort limits; each joint also reports the peak torque of the
designed motion against its limit, and branch 'torque' where that limit binds.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from ..core.design import BRANCHES, DesignError, design_lines


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a comma-separated list of numbers')


def _json_number(x: float):
    return x if math.isfinite(x) else None  # JSON has no inf: null means "A -> infinity"


def _joint_json(d) -> dict:
    return {**{k: _json_number(v) if isinstance(v, float) else v for k, v in d.as_dict().items()},
            'branch_rule': BRANCHES.get(d.branch, 'no motion (e(0) = 0): the joint holds')}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tvsl_design', description=__doc__.split('\n')[0])
    ap.add_argument('--e0', type=_floats, help='e_i(0) [rad], comma-separated')
    ap.add_argument('--model', help="an arm ('planar_2dof', 'scara_3dof' or a URDF path): "
                    'design one motion q0 -> target with the torque limit')
    ap.add_argument('--q0', type=_floats, help='with --model: start q(0) [rad or m]')
    ap.add_argument('--target', type=_floats, help='with --model: target q_d [rad or m]')
    ap.add_argument('--v-max', type=_floats, help='v_i max [rad/s] (--model: default URDF)')
    ap.add_argument('--a-max', type=_floats, help='a_i max [rad/s^2] (--model: default inf)')
    ap.add_argument('--c-f', type=_floats, required=True, help='final slopes c_fi [1/s]')
    ap.add_argument('--effort-limits', type=_floats,
                    help="with --model: |u_i| limits [N m or N]; default: the URDF's")
    ap.add_argument('--json', action='store_true', help='write JSON to standard output')
    args = ap.parse_args(argv)
    if args.model is not None:
        return _motion(ap, args)
    if args.e0 is None or args.v_max is None or args.a_max is None:
        ap.error('give --e0, --v-max and --a-max, or --model with --q0 and --target')
    try:
        designs = design_lines(args.e0, args.v_max, args.a_max, args.c_f)
    except (DesignError, ValueError) as exc:
        print(f'tvsl_design: {exc}', file=sys.stderr)
        return 2
    if args.json:
        json.dump({'joints': [_joint_json(d) for d in designs]}, sys.stdout, indent=2)
        print()
        return 0
    print(f'{"joint":>5} {"e0 [rad]":>10} {"A [1/s^2]":>10} {"t_f [s]":>8} {"J [rad s^2]":>11}  branch')
    for i, d in enumerate(designs, 1):
        print(f'{i:>5} {d.e0:>10.4f} {d.A:>10.4f} {d.t_f:>8.4f} {d.itae:>11.4f}  '
              f'{d.branch} ({BRANCHES[d.branch]})')
    return 0


def _motion(ap, args) -> int:
    """The --model form: one motion of a real arm, torque limit included."""
    from ..core.model import load_model
    from ..core.torque_design import design_motion

    if args.q0 is None or args.target is None:
        ap.error('--model needs --q0 and --target')
    if args.e0 is not None:
        ap.error('--e0 and --model are two forms: give one of them')
    try:
        model = load_model(args.model)
        v_max = model.velocity_limits if args.v_max is None else args.v_max
        a_max = math.inf if args.a_max is None else args.a_max
        md = design_motion(model, args.q0, args.target, v_max, a_max, args.c_f,
                           effort_limits=args.effort_limits)
    except ValueError as exc:  # ModelError, DesignError: both name the rule
        print(f'tvsl_design: {exc}', file=sys.stderr)
        return 2
    names = model.joint_names
    binding = None if md.binding is None else names[md.binding]
    if args.json:
        json.dump({'model': model.name, 'scale': md.scale, 'binding_joint': binding,
                   'joints': [{'name': nm, **_joint_json(d)} for nm, d in zip(names, md.lines)]},
                  sys.stdout, indent=2)
        print()
        return 0
    w = max(5, *(len(nm) for nm in names))
    print(f'{"joint":>{w}} {"e0 [rad]":>10} {"A [1/s^2]":>10} {"t_f [s]":>8} {"J [rad s^2]":>11} '
          f'{"peak |u|":>9} {"limit":>8}  branch')
    for nm, d in zip(names, md.lines):
        print(f'{nm:>{w}} {d.e0:>10.4f} {d.A:>10.4f} {d.t_f:>8.4f} {d.itae:>11.4f} '
              f'{d.peak_torque:>9.4g} {d.effort_limit:>8.4g}  {d.branch}')
    for nm, d in zip(names, md.lines):
        if math.isinf(d.A):
            print(f'tvsl_design: note: {nm}: A = inf, no acceleration limit shapes its line: it '
                  f'starts at its final slope, a step in de at t = 0 that no finite torque makes; '
                  f'give --a-max', file=sys.stderr)
    if binding is None:
        print('the torque limits do not bind: the lines of section 3')
    else:
        print(f'torque limit binds on {binding}: rates of section 3 scaled by {md.scale:.6g}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
