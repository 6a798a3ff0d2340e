"""Which start-up parameters came only from a wildcard section of a ``--params-file``.

A ROS 2 parameter file may hold sections for every node at once::

    /**:
      ros__parameters:
        use_sim_time: true
        law: dlsmc          # smc_controller's
    arm_sim:
      ros__parameters:
        lockstep: true

rcl hands *every* node all the parameters of a ``/**`` (or any ``*`` pattern) section that
matches it, and rclpy keeps them as the node's overrides; it does not say which section a
value came from. A name there that this node does not have belongs to another node (here
``law`` to smc_controller), so it is not a typo of ours and must not stop arm_sim. A name in a
section that names this node (``arm_sim:``, ``/arm_sim:``, ``/ns/arm_sim:``, or nested
``/ns: arm_sim:``) is still checked: an unknown one there is a typo. This module reads the
files named on the command line (``--params-file FILE`` after ``--ros-args``) to tell the two
apart.

:func:`missing_section_warnings` says when a file given with ``--params-file`` holds no section
that applies to the node at all (``smc_controler:``, a typo, or ``smc_controller:`` for a node
in a namespace): rcl then ignores the whole file for it without a word, and the node runs on its
defaults. A section applies as rcl matches it (measured with rclpy 7.1.6): its path, with a
leading ``/`` added, equals the node's fully qualified name, where ``*`` stands for one name
and ``**`` for any number (``/**``, ``/ns/*``, ``/**/smc_controller``); ``smc_controller:``
alone is ``/smc_controller``, outside any namespace.
"""
from __future__ import annotations

import difflib
import re
import sys

import yaml

PARAMS_KEY = 'ros__parameters'


def params_files(argv) -> list[str]:
    """The ``--params-file`` paths of the ROS arguments in `argv` (in order)."""
    out, ros = [], False
    it = iter(argv)
    for a in it:
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a == '--params-file':
            path = next(it, None)
            if path is not None:
                out.append(path)
    return out


def _flatten(d: dict, prefix: str = '') -> set:
    names = set()
    for k, v in d.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            names |= _flatten(v, name + '.')
        else:
            names.add(name)
    return names


def sections(data, path: str = ''):
    """(node path, its ros__parameters dict) of every section of a parameter file's `data`,
    nested namespaces too, in the file's order."""
    if not isinstance(data, dict):
        return
    for key, val in data.items():
        if not isinstance(val, dict):
            continue
        sub = f'{path}/{str(key).strip("/")}'
        if isinstance(val.get(PARAMS_KEY), dict):
            yield sub, val[PARAMS_KEY]
        yield from sections({k: v for k, v in val.items() if k != PARAMS_KEY}, sub)


def wildcard_only_names(node_fqn: str, argv=None) -> frozenset:
    """Names given to this node only by wildcard sections (and by no section naming it).

    Parameters
    ----------
    node_fqn : str
        the node's fully qualified name, e.g. '/arm_sim' or '/robot1/arm_sim'.
    argv : list of str, optional
        the process arguments (default sys.argv, what rclpy.init reads when given none).

    An unreadable file gives nothing here (rclpy has already refused it at init).
    """
    argv = sys.argv if argv is None else argv
    fqn = '/' + node_fqn.strip('/')
    name = fqn.rsplit('/', 1)[-1]
    wild, own = set(), set()
    for path in params_files(argv):
        try:
            with open(path, encoding='utf-8') as f:
                data = yaml.safe_load(f)
        except (OSError, yaml.YAMLError):
            continue
        for section, values in sections(data):
            names = _flatten(values)
            if '*' in section:
                wild |= names
            elif section in (fqn, '/' + name):
                own |= names
    return frozenset(wild - own)


def applies(section: str, fqn: str) -> bool:
    """rcl's match of a section path (``/ns/node``, ``/**``, ``/ns/*``) with a node's name."""
    rx = ''
    for tok in section.strip('/').split('/'):
        rx += '(?:/[^/]+)*' if tok == '**' else '/[^/]+' if tok == '*' else '/' + re.escape(tok)
    return re.fullmatch(rx, fqn) is not None


def missing_section_warnings(node_fqn: str, argv=None) -> list[str]:
    """One message per ``--params-file`` in `argv` (default sys.argv) that holds no section
    applying to the node `node_fqn` (module docstring), naming the sections it has."""
    argv = sys.argv if argv is None else argv
    fqn = '/' + node_fqn.strip('/')
    name = fqn.rsplit('/', 1)[-1]
    out = []
    for path in params_files(argv):
        try:
            with open(path, encoding='utf-8') as f:
                found = [sec for sec, _ in sections(yaml.safe_load(f))]
        except (OSError, yaml.YAMLError):
            continue  # rclpy has already refused it at init
        if any(applies(sec, fqn) for sec in found):
            continue
        near = difflib.get_close_matches(name, [sec.rsplit('/', 1)[-1] for sec in found],
                                         n=1, cutoff=0.75)
        hint = (f"; '{near[0]}' is not '{name}' -- a typo?" if near and near[0] != name else
                f'; {fqn} is in a namespace: name it in the section ({fqn}:) or use /**/{name}:'
                if near else '')
        out.append(f'--params-file {path} has no section for this node ({fqn}), so none of its '
                   f'parameters apply here and the defaults stand; its sections: '
                   f'{", ".join(found) or "none"} (a section applies when it is {fqn}, or a '
                   f'wildcard that matches it: /**, /**/{name}){hint}')
    return out
