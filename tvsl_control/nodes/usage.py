"""``--help`` of the node executables, answered before rclpy is initialised (no DDS, no ROS
context): usage, the module's description and the node's parameter table (core/params/tables.py)."""
from __future__ import annotations

import sys
import textwrap

HELP_FLAGS = ('-h', '--help')


def wants_help(argv) -> bool:
    """-h / --help among the arguments before any ``--ros-args`` (those are ROS's)."""
    args = list(argv[1:])
    if '--ros-args' in args:
        args = args[:args.index('--ros-args')]
    return any(a in HELP_FLAGS for a in args)


def text(name: str, params, description: str = '') -> str:
    """The help text: usage line, description, one entry per parameter."""
    from ..cli.param_reference import range_text
    lines = [f'usage: {name} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] '
             '[-r __ns:=/NS] ...]', '']
    if description:
        lines += [description.strip(), '']
    lines += ['parameters (ros2 param set /NODE NAME VALUE for the live ones):']
    for p in params:
        rng = range_text(p)
        head = (f'  {p.name} ({p.kind}, {p.unit}) default {p.default!r}'
                + (f', range {rng}' if rng else '') + ('' if p.live else ', read-only'))
        lines.append(head)
        lines += textwrap.wrap(p.description, width=92, initial_indent='      ',
                               subsequent_indent='      ')
    return '\n'.join(lines).replace('\\|', '|')


def exit_on_help(name: str, params, description: str = '', argv=None) -> None:
    """Print :func:`text` and exit 0 if `argv` (default sys.argv) asks for help."""
    argv = sys.argv if argv is None else argv
    if wants_help(argv):
        print(text(name, params, description))
        raise SystemExit(0)


__all__ = ['wants_help', 'text', 'exit_on_help']
