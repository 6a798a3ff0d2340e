"""tvsl_design: paper 000 section 3 -- optimal A_i, t_f,i, J_i for given e_i(0), v_max, a_max, c_f.

    tvsl_design --e0 3.14159,1.0472 --v-max 2 --a-max 4 --c-f 1,2 [--json]

A scalar applies to all joints; 'inf' drops a limit (sections 3.1 / 3.2 alone).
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tvsl_design', description=__doc__.split('\n')[0])
    ap.add_argument('--e0', type=_floats, required=True, help='e_i(0) [rad], comma-separated')
    ap.add_argument('--v-max', type=_floats, required=True, help='v_i max [rad/s]')
    ap.add_argument('--a-max', type=_floats, required=True, help='a_i max [rad/s^2]')
    ap.add_argument('--c-f', type=_floats, required=True, help='final slopes c_fi [1/s]')
    ap.add_argument('--json', action='store_true', help='write JSON to standard output')
    args = ap.parse_args(argv)
    try:
        designs = design_lines(args.e0, args.v_max, args.a_max, args.c_f)
    except (DesignError, ValueError) as exc:
        print(f'tvsl_design: {exc}', file=sys.stderr)
        return 2
    if args.json:
        json.dump({'joints': [{**{k: _json_number(v) if isinstance(v, float) else v
                                  for k, v in d.as_dict().items()},
                               'branch_rule': BRANCHES[d.branch]} for d in designs]},
                  sys.stdout, indent=2)
        print()
        return 0
    print(f'{"joint":>5} {"e0 [rad]":>10} {"A [1/s^2]":>10} {"t_f [s]":>8} {"J [rad s^2]":>11}  branch')
    for i, d in enumerate(designs, 1):
        print(f'{i:>5} {d.e0:>10.4f} {d.A:>10.4f} {d.t_f:>8.4f} {d.itae:>11.4f}  '
              f'{d.branch} ({BRANCHES[d.branch]})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
