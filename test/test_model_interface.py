"""Every arm model satisfies its protocol of core/dynamics/interface.py: the names
(``isinstance`` on the runtime_checkable protocols) and, since that checks names only, what each
member returns on sample states: shapes, D symmetric positive definite, D ddq + n = RNEA,
``inertia_and_bias`` = (D, n + F), rows = one state at a time."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.law_figures import ClosedFormNominal
from tvsl_control.core.dynamics.closed_form import closed_form_arm
from tvsl_control.core.dynamics.friction import Friction
from tvsl_control.core.dynamics.interface import ArmDynamics, ControllerModel
from tvsl_control.core.dynamics.joint_view import JointView
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.dynamics.model import ArmModel, ModelScale

RTOL = 1e-10
SCALE = ModelScale(inertia=0.9, coriolis=0.8, gravity=1.1, friction=0.7)
SCARA = load_model('scara_3dof').with_friction(Friction([0.5, 0.4, 0.3], [0.2, 0.1, 0.3]))
PANDA = load_model('example-robot-data/panda_description/urdf/panda.urdf')
# a subset (the fingers locked) in another order than the model's
PANDA_JOINTS = [f'panda_joint{i}' for i in (3, 1, 2, 7, 5, 4, 6)]


def _controller_models():
    return {'ArmModel': SCARA, 'NominalModel': SCARA.scaled(SCALE),
            'JointView': JointView(PANDA, SCALE, PANDA_JOINTS),
            'ClosedFormNominal': ClosedFormNominal(SCARA.scaled(SCALE))}


MODELS = {**_controller_models(), 'ClosedFormArm': closed_form_arm('scara_3dof')}


def _close(got, want):
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * np.max(np.abs(want)))


def _states(n, rows=4, seed=3):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.5, 1.5, (rows, n)), rng.uniform(-2.0, 2.0, (rows, n)),
            rng.uniform(-5.0, 5.0, (rows, n)))


@pytest.mark.parametrize('name', sorted(MODELS))
def test_each_model_is_arm_dynamics(name):
    m = MODELS[name]
    assert isinstance(m, ArmDynamics)
    n = m.n
    assert isinstance(n, int) and n > 0
    data = m.create_data()
    Q, DQ, DDQ = _states(n)
    for q, dq, ddq in zip(Q, DQ, DDQ):
        D, C, G = m.inertia(q, data), m.coriolis(q, dq, data), m.gravity(q, data)
        h, F, tau = m.nonlinear(q, dq, data), m.friction_torque(dq), m.inverse_dynamics(q, dq, ddq,
                                                                                       data)
        assert D.shape == C.shape == (n, n)
        assert G.shape == h.shape == F.shape == tau.shape == (n,)
        np.testing.assert_array_equal(D, D.T)
        assert np.min(np.linalg.eigvalsh(D)) > 0.0
        _close(h, C @ dq + G)
        _close(D @ ddq + h, tau)       # RNEA = D q'' + C q' + G
    # the torque design's rows: (N, n) in, the single-state results row by row out
    rows = m.inverse_dynamics(Q, DQ, DDQ, data)
    assert rows.shape == Q.shape
    _close(rows, np.array([m.inverse_dynamics(*x, data) for x in zip(Q, DQ, DDQ)]))
    _close(m.friction_torque(DQ), np.array([m.friction_torque(dq) for dq in DQ]))


@pytest.mark.parametrize('name', sorted(_controller_models()))
def test_each_controller_model_is_a_controller_model(name):
    m = MODELS[name]
    assert isinstance(m, ControllerModel)
    n = m.n
    assert isinstance(m.name, str) and len(tuple(m.joint_names)) == n
    assert np.shape(m.effort_limits) == (n,) and np.all(np.asarray(m.effort_limits) > 0)
    assert isinstance(m.scale, ModelScale) and isinstance(m.base, ArmModel)
    data = m.create_data()
    for q, dq, _ in zip(*_states(n)):
        D, b = m.inertia_and_bias(q, dq, data)
        assert D.shape == (n, n) and b.shape == (n,)
        _close(D, m.inertia(q, data))
        _close(b, m.nonlinear(q, dq, data) + m.friction_torque(dq))


def test_the_arm_is_its_own_exact_estimate_and_a_closed_form_arm_is_no_law_model():
    assert SCARA.base is SCARA and SCARA.scale == ModelScale()
    assert isinstance(SCARA.scaled(SCALE).base, ArmModel)
    assert not isinstance(MODELS['ClosedFormArm'], ControllerModel)  # no names, no limits
