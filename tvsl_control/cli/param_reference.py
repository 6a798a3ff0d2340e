"""Print the parameter reference (Markdown) from the parameter tables the nodes declare from.

    python -m tvsl_control.cli.param_reference > section.md

The README's "Parameter reference" section is this output; test_readme.py keeps them equal.
"""
from __future__ import annotations

import sys

from ..core.params.tables import CONTROLLER_PARAMS, PLANT_PARAMS, RECORDER_PARAMS


def range_text(p) -> str:
    """The range column of a parameter: its choices, or its bounds."""
    if p.choices:
        return ' \\| '.join(f'`{c}`' for c in p.choices)
    return p.bounds_text()


def table(node: str, params) -> str:
    rows = [f'### `{node}`', '',
            '| parameter | type | unit | range | default | live | description |',
            '|---|---|---|---|---|---|---|']
    for p in params:
        default = repr(p.default) if not isinstance(p.default, str) else f"'{p.default}'"
        cell = lambda text: str(text).replace('|', '\\|')
        rows.append(f'| `{p.name}` | {p.kind} | {cell(p.unit)} | {range_text(p)} | `{default}` | '
                    f'{"yes" if p.live else "no (read-only)"} | {cell(p.description)} |')
    return '\n'.join(rows)


def reference() -> str:
    return '\n\n'.join((table('arm_sim', PLANT_PARAMS), table('smc_controller', CONTROLLER_PARAMS),
                        table('mcap_recorder', RECORDER_PARAMS)))


def main(argv=None) -> int:
    print(reference())
    return 0


if __name__ == '__main__':
    sys.exit(main())
