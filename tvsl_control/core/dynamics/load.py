"""Arms by name or path: the builtin arms of the papers, URDF files, example-robot-data.

Builtin arms (:data:`BUILTIN_MODELS`, package data ``tvsl_control/urdf/*.urdf``):

``planar_2dof``
    Paper 000 eq. 24: l1 = 0.4 m, l2 = 0.3 m, point masses m1 = m2 = 1 kg, g = 9.81 m/s^2,
    no friction.
``scara_3dof``
    Paper 001 eq. 48 in its consistent form (the printed D12 has the wrong sign, see
    :mod:`tvsl_control.core.dynamics.closed_form`): m = (1.0, 0.8, 0.5) kg, l1 = 1.0, l2 = 0.8 m,
    g = 9.8 m/s^2, friction of eq. 49: viscous 12, Coulomb 0.2 on every joint.
"""
from __future__ import annotations

import os
from importlib import resources

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .friction import Friction
from .model import ArmModel
from .urdf_arm import ERD_PREFIX, UrdfArmError, example_robot_data_path

__all__ = ['BUILTIN_MODELS', 'builtin_urdf_path', 'load_model']

BUILTIN_MODELS = ('planar_2dof', 'scara_3dof')

_BUILTIN_DEFAULTS = {
    # name: (gravity [m/s^2], viscous [N m s/rad], coulomb [N m])
    'planar_2dof': (9.81, 0.0, 0.0),
    'scara_3dof': (9.8, 12.0, 0.2),
}


def builtin_urdf_path(name: str) -> str:
    """Filesystem path of a builtin arm's URDF (package data)."""
    if name not in BUILTIN_MODELS:
        raise ModelError(f'unknown builtin model {name!r}; builtins: {", ".join(BUILTIN_MODELS)}')
    ref = resources.files('tvsl_control').joinpath('urdf', f'{name}.urdf')
    path = os.fspath(ref)
    if not os.path.isfile(path):
        raise ModelError(f'builtin model {name!r}: URDF missing from the package ({path})')
    return path


def load_model(spec: str) -> ArmModel:
    """A builtin arm by name (with its paper's g and friction), or an arm from a URDF path.

    Parameters
    ----------
    spec : str
        'planar_2dof' (g = 9.81, no friction), 'scara_3dof' (g = 9.8, eq. 49 friction: viscous
        12, Coulomb 0.2 on every joint), a path to a URDF file (g = 9.81, no friction), or
        'example-robot-data/<path under robots/>' (a URDF of the installed example-robot-data
        package, e.g. 'example-robot-data/panda_description/urdf/panda.urdf').

    Raises
    ------
    ModelError
        Unknown name (neither a builtin nor an existing file), or a URDF that cannot be loaded.
    """
    spec = os.fspath(spec)
    if spec in BUILTIN_MODELS:
        g, visc, coul = _BUILTIN_DEFAULTS[spec]
        path = builtin_urdf_path(spec)
        pm = pin.buildModelFromUrdf(path)
        n = pm.nv
        return ArmModel(pm, name=spec, gravity=g, urdf_path=path,
                        friction=Friction(np.full(n, visc), np.full(n, coul)))
    if spec.startswith(ERD_PREFIX):
        try:
            return ArmModel.from_urdf(example_robot_data_path(spec[len(ERD_PREFIX):]))
        except UrdfArmError as exc:
            raise ModelError(f'model {spec!r}: {exc}') from None
    looks_like_path = os.sep in spec or spec.endswith('.urdf') or os.path.exists(spec)
    if not looks_like_path:
        raise ModelError(f'unknown model {spec!r}: not a builtin ({", ".join(BUILTIN_MODELS)}) '
                         'and not a URDF path')
    return ArmModel.from_urdf(spec)
