"""URDF arms nobody here wrote: continuous joints as angles, example-robot-data's files, wrapping.

Continuous joints
-----------------
Pinocchio loads a URDF ``continuous`` joint as an unbounded revolute joint (``JointModelRUBX``,
``RUBY``, ``RUBZ`` or ``RevoluteUnboundedUnaligned``) whose configuration is the pair
``(cos theta, sin theta)``: nq = 2, nv = 1. The laws and the plant here work on nv-sized
angles, as ros2_control does (``joint_states.position`` of a continuous joint is its angle). So
:func:`angle_model` rebuilds such a model with each unbounded joint replaced by the bounded
revolute joint about the same axis (``RX``/``RY``/``RZ``/``RevoluteUnaligned``), with no position
limit, the same placement, inertia, effort and velocity limits. Its dynamics at an angle theta
are those of the raw model at ``pin.integrate(raw, pin.neutral(raw), theta)`` -- the rotation
matrix of the joint depends on theta only through (cos theta, sin theta) -- and
``test/test_urdf_arms.py`` checks D, C, G against the raw URDF model at that configuration
(:func:`configuration`). The plant therefore integrates the angle itself (unwrapped: arm_sim
publishes the angle as it accumulates, e.g. 7.0 rad after more than one turn), and the
controller takes the error of a continuous joint the short way round (:func:`wrap_near`).

Mimic joints
------------
Pinocchio 4.1 builds a mimic joint only with ``buildModelFromUrdf(..., mimic=True)``, and then
its ABA (what the plant integrates with) refuses the model ("This algorithm does not support
Joint Mimic type"). So a mimic joint is loaded as an independent joint (Pinocchio's default):
Panda's ``panda_finger_joint2`` is a joint of its own. Left out of ``joints`` it is held where it
is by arm_sim's gripper hold and locked by the controller, as its leader is, so the two fingers
stay together as a gripper's controller keeps them.

example-robot-data
------------------
:func:`example_robot_data_path` finds a file of the installed ``example-robot-data`` package
from the package's own record of its files (``importlib.metadata``), wherever pip put it; a
model spec ``example-robot-data/<path under robots/>`` (e.g.
``example-robot-data/panda_description/urdf/panda.urdf``) names one in a parameter file that
works on any machine.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pinocchio as pin

__all__ = ['ERD_PREFIX', 'example_robot_data_path', 'angle_model', 'configuration',
           'wrap_near', 'unique_frame_names', 'singular_joints', 'urdf_cause', 'SINGULAR']

ERD_PREFIX = 'example-robot-data/'
_ERD_ROBOTS = 'share/example-robot-data/robots/'

# unbounded revolute (nq = 2) -> the bounded one about the same axis (nq = 1)
_BOUNDED = {'JointModelRUBX': pin.JointModelRX, 'JointModelRUBY': pin.JointModelRY,
            'JointModelRUBZ': pin.JointModelRZ}


class UrdfArmError(ValueError):
    """A URDF arm that cannot be used: missing package file, a joint type not supported."""


def example_robot_data_path(relative: str) -> str:
    """The file ``robots/<relative>`` of the installed example-robot-data package.

    Parameters
    ----------
    relative : str
        Path under the package's ``robots/`` directory, e.g. ``ur_description/urdf/ur5_robot.urdf``.

    Raises
    ------
    UrdfArmError
        The package is not installed or has no such file.
    """
    import importlib.metadata as md
    try:
        dist = md.distribution('example-robot-data')
    except md.PackageNotFoundError:
        raise UrdfArmError('example-robot-data is not installed (pip install '
                           'example-robot-data; pinned in requirements.txt)') from None
    want = _ERD_ROBOTS + relative.strip('/')
    for f in dist.files or ():
        if str(f).replace(os.sep, '/').endswith(want):
            path = os.fspath(dist.locate_file(f))
            if os.path.isfile(path):
                return path
    raise UrdfArmError(f'example-robot-data has no file robots/{relative}')


def _bounded(jm, q_neutral):
    short = jm.shortname()
    if short in _BOUNDED:
        return _BOUNDED[short]()
    if short == 'JointModelRevoluteUnboundedUnaligned':
        # the Python binding shows no axis: it is the angular part of the motion subspace S
        d = jm.createData()
        jm.calc(d, q_neutral)
        return pin.JointModelRevoluteUnaligned(np.array(d.S, dtype=float).reshape(-1)[3:6])
    return None


def angle_model(pm: 'pin.Model') -> tuple['pin.Model', tuple[bool, ...]]:
    """The model with every continuous joint as an unlimited revolute one (module docstring).

    Returns
    -------
    model : pinocchio.Model
        ``pm`` itself when it has no unbounded joint, else a new model with nq = nv.
    continuous : tuple of bool
        Per joint (in the model's order): True where the URDF joint is continuous.

    Raises
    ------
    UrdfArmError
        A joint with nq != nv that is not an unbounded revolute one (floating, spherical, mimic).
    """
    flags = []
    q0 = pin.neutral(pm)
    for j in range(1, pm.njoints):
        jm = pm.joints[j]
        if jm.nq == jm.nv:
            flags.append(False)
        elif _bounded(jm, q0) is not None:
            flags.append(True)
        else:
            raise UrdfArmError(f'joint {pm.names[j]!r} is {jm.shortname()} (nq = {jm.nq}, '
                               f'nv = {jm.nv}): only revolute, continuous and prismatic '
                               'joints are supported')
    if not any(flags):
        return pm, tuple(flags)
    out = pin.Model()
    out.name = pm.name
    for j, cont in zip(range(1, pm.njoints), flags):
        jm = pm.joints[j]
        iq, nq, iv, nv = pm.idx_qs[j], pm.nqs[j], pm.idx_vs[j], pm.nvs[j]
        eff = np.array(pm.effortLimit[iv:iv + nv])
        vel = np.array(pm.velocityLimit[iv:iv + nv])
        if cont:
            new = _bounded(jm, q0)
            lo, hi = np.full(1, -math.inf), np.full(1, math.inf)
        else:
            new = jm
            lo = np.array(pm.lowerPositionLimit[iq:iq + nq])
            hi = np.array(pm.upperPositionLimit[iq:iq + nq])
        jid = out.addJoint(int(pm.parents[j]), new, pm.jointPlacements[j], pm.names[j], eff, vel,
                           lo, hi)
        out.appendBodyToJoint(jid, pm.inertias[j], pin.SE3.Identity())
    # the frames as they are: the joints keep their indices, so each frame's parent joint and
    # parent frame still hold. Without them pin.buildReducedModel (a `joints` subset) reads
    # past the end of the frame vector and segfaults (issue 25). append_inertia=False: the
    # joint inertias copied above already hold every frame's inertia
    for f in list(pm.frames)[1:]:  # frame 0 is the universe, which pin.Model() has
        out.addFrame(pin.Frame(f), False)
    out.armature = np.array(pm.armature)
    out.gravity = pm.gravity
    return out, tuple(flags)


def configuration(raw: 'pin.Model', q) -> np.ndarray:
    """The raw (URDF) model's configuration for the angles ``q`` (nv-sized) of its angle model:
    ``pin.integrate(raw, pin.neutral(raw), q)`` -- (cos, sin) for a continuous joint, the value
    itself for revolute and prismatic ones (their neutral is 0)."""
    return pin.integrate(raw, pin.neutral(raw), np.asarray(q, dtype=float))


def wrap_near(q, centre, mask) -> np.ndarray:
    """``q`` with its masked entries moved by whole turns into [centre - pi, centre + pi).

    The law then sees ``e = q - q_d`` of a continuous joint wrapped to [-pi, pi) (``centre`` =
    q_d): the short way round. Unmasked entries are returned unchanged (the same floats).
    """
    q = np.array(q, dtype=float)
    c = np.asarray(centre, dtype=float)[mask]
    q[mask] = c + (np.mod(q[mask] - c + math.pi, 2.0 * math.pi) - math.pi)
    return q


SINGULAR = 1e-9
"""D(q)'s smallest eigenvalue over its largest below which a model is refused (singular)."""


def unique_frame_names(pm) -> None:
    """Rename, in place, the non-joint frames whose name another frame has (SO-100's link
    'gripper' beside its joint 'gripper'): pin.buildReducedModel looks the frames of a
    `joints` subset up by name and throws "Several frames match the filter"."""
    names = [f.name for f in pm.frames]
    for i, f in enumerate(pm.frames):
        if names.count(f.name) > 1 and f.type != pin.FrameType.JOINT:
            g = pin.Frame(f)
            g.name = f'{f.name}_{str(f.type).rsplit(".", 1)[-1].lower()}'
            pm.frames[i] = g


def singular_joints(M, joint_names) -> str | None:
    """None, or why D(q) = ``M`` is singular, naming the joints that move no inertia about
    their axis (massless links, or a point mass on the axis): ABA answers such a model
    with NaN, so both nodes refuse it."""
    w, V = np.linalg.eigh(M)
    if w[-1] > 0.0 and w[0] > SINGULAR * w[-1]:
        return None
    null = V[:, w <= SINGULAR * max(w[-1], 0.0)]
    weak = np.flatnonzero(np.abs(null).max(axis=1) > 0.3) if null.size else np.arange(len(w))
    listed = [joint_names[i] for i in weak[:8]]
    more = f' and {weak.size - 8} more' if weak.size > 8 else ''
    return (f'D(q) is singular (smallest eigenvalue {w[0]:.3g} of {w[-1]:.3g} kg m^2): joints '
            f'{listed}{more} move no inertia about their axes (links without mass, or a point '
            'mass on the axis); the plant cannot be integrated')


def urdf_cause(path: str) -> str:
    """What urdfdom printed on stderr but Pinocchio's exception does not say, when the XML
    shows it: not well-formed, no <robot> root, or a <robot> without a name."""
    import xml.etree.ElementTree as ET
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        return f' (not well-formed XML: {exc})'
    except OSError:
        return ''
    if root.tag != 'robot':
        return f' (its root element is <{root.tag}>, not <robot>)'
    if not root.get('name'):
        return ' (its <robot> element has no name attribute, which urdfdom requires)'
    return ''
