"""tvsl_design: paper 000 section 3 -- optimal A_i, t_f,i, J_i for given e_i(0), v_max, a_max, c_f.

    tvsl_design --e0 3.14159,1.0472 --v-max 2 --a-max 4 --c-f 1,2 [--json]
    tvsl_design --model NAME|URDF --q0 ... --target ... [--v-max ...] [--a-max ...] --c-f ...
                [--effort-limits ...] [--joints J1,J2,...] [--json]

Lists are comma-separated, one value per joint; a scalar applies to all joints; 'inf' drops a
limit (sections 3.1 / 3.2 alone). A list may start with a minus sign, as its own argument
(``--q0 -0.2,-1.2``) or joined (``--q0=-0.2,-1.2``). The --model form designs one motion of
that arm with its torque limit as a third constraint (core/design/torque.py): --v-max defaults
to the URDF's velocity limits, --a-max to none, --effort-limits to the URDF's effort limits;
each joint also reports the peak torque of the designed motion against its limit, and branch
'torque' where that limit binds. --joints designs the motion of those joints only (every list
then has one value per joint of --joints, in its order): the others are held at 0, or at the
limit nearer to 0 where 0 is outside their limits -- where smc_controller locks them until it
measures them.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys

from ..core.design.tvsl_lines import BRANCHES, DesignError, design_lines


# the options that take a list of numbers, and such a list when it starts with a minus sign
_LISTS = ('--e0', '--q0', '--target', '--v-max', '--a-max', '--c-f', '--effort-limits')
_NEGATIVE_LIST = re.compile(r'-\s*(\d|\.\d|inf)', re.IGNORECASE)


def _join_negative_lists(argv: list[str]) -> list[str]:
    """``--q0 -0.2,-1.2`` as ``--q0=-0.2,-1.2``: argparse takes a word that starts with '-'
    for an option unless it is one negative number, and refuses the list ('expected one
    argument')."""
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        if tok in _LISTS and i + 1 < len(argv) and _NEGATIVE_LIST.match(argv[i + 1]):
            out.append(f'{tok}={argv[i + 1]}')
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def _names(text: str) -> list[str]:
    names = [x.strip() for x in text.split(',') if x.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f'{text!r} names no joint')
    return names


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
    head, _, rest = __doc__.partition('\n\n')
    ap = argparse.ArgumentParser(prog='tvsl_design', description=head, epilog=rest,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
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
    ap.add_argument('--joints', type=_names,
                    help='with --model: the joints that move, comma-separated; every list then '
                    'gives values for these only, in this order; the others are held at 0 (or '
                    'the limit nearer to 0)')
    ap.add_argument('--json', action='store_true', help='write JSON to standard output')
    args = ap.parse_args(_join_negative_lists(sys.argv[1:] if argv is None else list(argv)))
    if args.model is not None:
        return _motion(ap, args)
    if args.joints is not None:
        ap.error('--joints needs --model (the joints of which arm?)')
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


def _in_order(values, order):
    """A per-joint list (--joints order) in the model's order; a scalar or None as it is (a
    wrong length is left for design_motion to name)."""
    if values is None or len(values) != len(order):
        return values
    return [values[k] for k in order]


def _model(args):
    """(model, order, held): the arm, or the view of its --joints in the model's order;
    `order` maps that order to --joints' (rows shown as given); held = {name: position}."""
    from ..core.dynamics.load import load_model
    from ..core.dynamics.joint_view import JointView, resolve_joints

    model = load_model(args.model)
    if args.joints is None:
        return model, list(range(model.n)), {}
    idx = resolve_joints(args.joints, model, what='--joints')
    # the view in the model's order: the torque design evaluates the reduced model in it
    order = sorted(range(len(idx)), key=lambda k: idx[k])
    view = JointView(model, None, [args.joints[k] for k in order])
    return view, order, dict(zip(view.locked_names, view.locked_positions.tolist()))


def _motion(ap, args) -> int:
    """The --model form: one motion of a real arm, torque limit included."""
    from ..core.dynamics.joint_view import joint_limits
    from ..core.design.torque import design_motion

    if args.q0 is None or args.target is None:
        ap.error('--model needs --q0 and --target')
    if args.e0 is not None:
        ap.error('--e0 and --model are two forms: give one of them')
    try:
        model, order, held = _model(args)
        v_max = joint_limits(model).velocity if args.v_max is None else \
            _in_order(args.v_max, order)
        a_max = math.inf if args.a_max is None else _in_order(args.a_max, order)
        md = design_motion(model, _in_order(args.q0, order), _in_order(args.target, order),
                           v_max, a_max, _in_order(args.c_f, order),
                           effort_limits=_in_order(args.effort_limits, order))
    except ValueError as exc:  # ModelError, DesignError: both name the rule
        print(f'tvsl_design: {exc}', file=sys.stderr)
        return 2
    back = [order.index(k) for k in range(len(order))]  # --joints order from the model's
    names = [model.joint_names[i] for i in back]
    lines = [md.lines[i] for i in back]
    binding = None if md.binding is None else model.joint_names[md.binding]
    if args.json:
        json.dump({'model': model.name, 'scale': md.scale, 'binding_joint': binding,
                   'held': held,
                   'joints': [{'name': nm, **_joint_json(d)} for nm, d in zip(names, lines)]},
                  sys.stdout, indent=2)
        print()
        return 0
    w = max(5, *(len(nm) for nm in names))
    print(f'{"joint":>{w}} {"e0 [rad]":>10} {"A [1/s^2]":>10} {"t_f [s]":>8} {"J [rad s^2]":>11} '
          f'{"peak |u|":>9} {"limit":>8}  branch')
    for nm, d in zip(names, lines):
        print(f'{nm:>{w}} {d.e0:>10.4f} {d.A:>10.4f} {d.t_f:>8.4f} {d.itae:>11.4f} '
              f'{d.peak_torque:>9.4g} {d.effort_limit:>8.4g}  {d.branch}')
    if held:
        print('held (not in --joints): '
              + ', '.join(f'{nm} = {x:g}' for nm, x in held.items()))
    if args.a_max is None:  # with --a-max the user chose each limit, 'inf' included
        for nm, d in zip(names, lines):
            if math.isinf(d.A) and d.e0 != 0.0:  # e0 = 0: the joint holds, it has no line
                print(f'tvsl_design: note: {nm}: A = inf, no acceleration limit shapes its '
                      f'line: it starts at its final slope, a step in de at t = 0 that no '
                      f'finite torque makes; give --a-max', file=sys.stderr)
    if binding is None:
        print('the torque limits do not bind: the lines of section 3')
    else:
        print(f'torque limit binds on {binding}: rates of section 3 scaled by {md.scale:.6g}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
