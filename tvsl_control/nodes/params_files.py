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
"""
from __future__ import annotations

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


def _sections(data, path: str = ''):
    """(node path, parameter names) of every ros__parameters section, nested namespaces too."""
    if not isinstance(data, dict):
        return
    for key, val in data.items():
        if not isinstance(val, dict):
            continue
        sub = f'{path}/{str(key).strip("/")}'
        if PARAMS_KEY in val and isinstance(val[PARAMS_KEY], dict):
            yield sub, _flatten(val[PARAMS_KEY])
        yield from _sections({k: v for k, v in val.items() if k != PARAMS_KEY}, sub)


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
        for section, names in _sections(data):
            if '*' in section:
                wild |= names
            elif section in (fqn, '/' + name):
                own |= names
    return frozenset(wild - own)
