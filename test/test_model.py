"""ArmModel / closed forms: Pinocchio's dynamics of the builtin URDFs against the papers'
closed forms, the closed forms against the arms' kinematics, and the model API."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from tvsl_control.core.dynamics import closed_form as cf
from tvsl_control.core.dynamics.errors import ModelError
from tvsl_control.core.dynamics.friction import Friction
from tvsl_control.core.dynamics.load import BUILTIN_MODELS, builtin_urdf_path, load_model
from tvsl_control.core.dynamics.model import ArmModel, ModelScale, NominalModel

N_STATES = 250
TOL = 1e-9


def _states(n, seed, count=N_STATES, prismatic_last=False):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (count, n))
    if prismatic_last:
        q[:, -1] = rng.uniform(-1.0, 1.0, count)
    dq = rng.uniform(-5.0, 5.0, (count, n))
    ddq = rng.uniform(-10.0, 10.0, (count, n))
    return q, dq, ddq


CASES = [('planar_2dof', cf.closed_form_arm('planar_2dof'), 11),
         ('scara_3dof', cf.closed_form_arm('scara_3dof'), 12)]


# ----------------------------------------------------------------- Pinocchio == closed form
@pytest.mark.parametrize('name, arm, seed', CASES)
def test_pinocchio_matches_closed_form(name, arm, seed):
    model = load_model(name)
    data = model.create_data()
    q, dq, ddq = _states(model.n, seed, prismatic_last=(name == 'scara_3dof'))
    D_cf, C_cf, G_cf = arm.inertia(q), arm.coriolis(q, dq), arm.gravity(q)
    for k in range(N_STATES):
        D = model.inertia(q[k], data)
        C = model.coriolis(q[k], dq[k], data)
        G = model.gravity(q[k], data)
        h = model.nonlinear(q[k], dq[k], data)
        np.testing.assert_allclose(D, D_cf[k], rtol=0, atol=TOL)
        np.testing.assert_array_equal(D, D.T)
        np.testing.assert_allclose(C, C_cf[k], rtol=0, atol=TOL)
        np.testing.assert_allclose(G, G_cf[k], rtol=0, atol=TOL)
        np.testing.assert_allclose(h - G, C_cf[k] @ dq[k], rtol=0, atol=TOL)   # C dq
        rnea = pin.rnea(model.pin_model, data, q[k], dq[k], ddq[k])
        np.testing.assert_allclose(D_cf[k] @ ddq[k] + C_cf[k] @ dq[k] + G_cf[k], rnea,
                                   rtol=0, atol=TOL)
        # energies
        assert model.kinetic_energy(q[k], dq[k], data) == pytest.approx(
            0.5 * dq[k] @ D_cf[k] @ dq[k], abs=TOL)


@pytest.mark.parametrize('name, arm, seed', CASES)
def test_forward_dynamics_solves_eq1_with_friction(name, arm, seed):
    model = load_model(name).with_friction(Friction([3.0] * (2 if name == 'planar_2dof' else 3),
                                                    [0.7] * (2 if name == 'planar_2dof' else 3)))
    data = model.create_data()
    q, dq, tau = _states(model.n, seed + 100, count=200)
    dq[::7, 0] = 0.0   # sgn(0) = 0 on some samples
    for k in range(200):
        ddq = model.forward_dynamics(q[k], dq[k], tau[k], data)
        F = 3.0 * dq[k] + 0.7 * np.sign(dq[k])
        lhs = arm.inertia(q[k]) @ ddq + arm.coriolis(q[k], dq[k]) @ dq[k] + arm.gravity(q[k]) + F
        np.testing.assert_allclose(lhs, tau[k], rtol=0, atol=1e-9)


def test_potential_energy_differences_match_closed_form():
    for name, arm, seed in CASES:
        model = load_model(name)
        q, _, _ = _states(model.n, seed + 5, count=50, prismatic_last=True)
        V = np.array([model.potential_energy(x) for x in q])
        # Pinocchio's zero of V may differ by a constant: compare differences
        np.testing.assert_allclose(V - V[0], arm.potential_energy(q) - arm.potential_energy(q[0]),
                                   rtol=0, atol=1e-9)


@pytest.mark.parametrize('name, arm, seed', CASES)
def test_skew_symmetry_of_Ddot_minus_2C(name, arm, seed):
    """N = D' - 2C is skew: dD/dt along dq by central differences.

    eps = 1e-5: truncation error eps^2 |dq|^3 |D'''| / 6 <= 1e-10 * 125 * 1.5 / 6 ~ 3e-9
    (|dq_i| <= 5, |D'''| <= 2 l1 l2 (m2/2 + m3) = 1.44 for the SCARA), round-off
    ~ 1e-16 |D| / eps ~ 1e-10; tolerance 5e-8.
    """
    model = load_model(name)
    data = model.create_data()
    q, dq, _ = _states(model.n, seed + 1, count=200, prismatic_last=True)
    eps = 1e-5
    worst = 0.0
    for k in range(200):
        Ddot = (model.inertia(q[k] + eps * dq[k], data)
                - model.inertia(q[k] - eps * dq[k], data)) / (2 * eps)
        N = Ddot - 2.0 * model.coriolis(q[k], dq[k], data)
        worst = max(worst, np.abs(N + N.T).max())
        # and x^T N x = 0 for any x (the property law (5) needs)
        x = dq[k][::-1]
        assert abs(x @ N @ x) < 5e-8 * (x @ x)
    assert worst < 5e-8


def test_printed_eq48_is_inconsistent():
    """Documents why the consistent SCARA is used: with the printed D12 = -(...) and the
    printed C (C21 = -..., C12 = -q2' (m2/2 + m3) l1 l2 sin q2), D' - 2C is not skew."""
    m1, m2, m3, l1, l2 = 1.0, 0.8, 0.5, 1.0, 0.8
    q2, dq1, dq2 = 0.7, 1.3, -0.4
    b = l1 * l2 * (m2 / 2 + m3)
    d22 = l2 ** 2 * (m2 / 3 + m3)
    # printed: D12 = -b cos q2 - d22  ->  dD12/dt = b sin q2 dq2 ; D11' = -2 b sin q2 dq2
    Ddot = np.array([[-2 * b * math.sin(q2) * dq2, b * math.sin(q2) * dq2],
                     [b * math.sin(q2) * dq2, 0.0]])
    C = np.array([[-dq2 * (m2 + 2 * m3) * l1 * l2 * math.sin(q2), -dq2 * b * math.sin(q2)],
                  [-dq1 * b * math.sin(q2), 0.0]])
    N = Ddot - 2 * C
    assert np.abs(N + N.T).max() > 0.1
    # while the consistent form's closed-form C is skew-compatible (checked above with Pinocchio)
    D = cf.scara_inertia
    eps = 1e-6
    q = np.array([0.2, q2, 0.0])
    dq = np.array([dq1, dq2, 0.0])
    Ddot_c = (D(q + eps * dq) - D(q - eps * dq)) / (2 * eps)
    Nc = Ddot_c - 2 * cf.scara_coriolis(q, dq)
    assert np.abs(Nc + Nc.T).max() < 1e-8


# ----------------------------------------------------------------- closed forms from kinematics
def _num_jac(f, q, eps=1e-6):
    cols = []
    for i in range(q.size):
        e = np.zeros(q.size)
        e[i] = eps
        cols.append((f(q + e) - f(q - e)) / (2 * eps))
    return np.stack(cols, axis=-1)


def _planar_points(q, l1=0.4, l2=0.3):
    p1 = l1 * np.array([math.cos(q[0]), math.sin(q[0])])       # (x, z): vertical plane
    return p1, p1 + l2 * np.array([math.cos(q[0] + q[1]), math.sin(q[0] + q[1])])


def _scara_bodies(q, l1=1.0, l2=0.8):
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    c12, s12 = math.cos(q[0] + q[1]), math.sin(q[0] + q[1])
    elbow = l1 * np.array([c1, s1, 0.0])
    com1 = 0.5 * elbow
    com2 = elbow + 0.5 * l2 * np.array([c12, s12, 0.0])
    p3 = elbow + l2 * np.array([c12, s12, 0.0]) + np.array([0.0, 0.0, -q[2]])
    return com1, com2, p3


def test_planar_closed_form_from_kinematics():
    """D = sum m J^T J of the point masses, G = dV/dq, V = sum m g z (independent of Pinocchio)."""
    m1 = m2 = 1.0
    g = 9.81
    q_all, dq_all, _ = _states(2, 3, count=50)
    for q, dq in zip(q_all, dq_all):
        J1 = _num_jac(lambda x: _planar_points(x)[0], q)
        J2 = _num_jac(lambda x: _planar_points(x)[1], q)
        D = m1 * J1.T @ J1 + m2 * J2.T @ J2
        np.testing.assert_allclose(cf.planar_inertia(q), D, atol=1e-8)
        V = lambda x: g * (m1 * _planar_points(x)[0][1] + m2 * _planar_points(x)[1][1])  # noqa
        np.testing.assert_allclose(cf.planar_gravity(q), _num_jac(lambda x: np.array([V(x)]), q)[0],
                                   atol=1e-7)
        assert cf.planar_potential_energy(q) == pytest.approx(V(q), abs=1e-12)
        _check_christoffel(cf.planar_inertia, cf.planar_coriolis, q, dq)


def test_scara_closed_form_from_kinematics():
    """D = sum m Jc^T Jc + I_zz Jw^T Jw of the rods and the point mass (I = m l^2 / 12)."""
    m1, m2, m3, l1, l2, g = 1.0, 0.8, 0.5, 1.0, 0.8, 9.8
    Jw1 = np.array([[1.0, 0.0, 0.0]])
    Jw2 = np.array([[1.0, 1.0, 0.0]])
    q_all, dq_all, _ = _states(3, 4, count=50, prismatic_last=True)
    for q, dq in zip(q_all, dq_all):
        Jc = [_num_jac(lambda x, i=i: _scara_bodies(x)[i], q) for i in range(3)]
        D = (m1 * Jc[0].T @ Jc[0] + m2 * Jc[1].T @ Jc[1] + m3 * Jc[2].T @ Jc[2]
             + m1 * l1 ** 2 / 12 * Jw1.T @ Jw1 + m2 * l2 ** 2 / 12 * Jw2.T @ Jw2)
        np.testing.assert_allclose(cf.scara_inertia(q), D, atol=1e-8)
        V = lambda x: g * m3 * _scara_bodies(x)[2][2]  # noqa: E731  (rods stay at z = 0)
        np.testing.assert_allclose(cf.scara_gravity(q), _num_jac(lambda x: np.array([V(x)]), q)[0],
                                   atol=1e-7)
        _check_christoffel(cf.scara_inertia, cf.scara_coriolis, q, dq)


def _check_christoffel(Dfun, Cfun, q, dq):
    """C_kj = sum_i (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) dq_i / 2, dD by finite differences."""
    n = q.size
    dD = _num_jac(Dfun, q)   # dD[k, j, i] = dD_kj / dq_i
    C = np.zeros((n, n))
    for k in range(n):
        for j in range(n):
            C[k, j] = 0.5 * sum((dD[k, j, i] + dD[k, i, j] - dD[i, j, k]) * dq[i] for i in range(n))
    np.testing.assert_allclose(Cfun(q, dq), C, atol=1e-7)


def test_closed_form_batch_equals_loop_and_paper_rows():
    q, dq, _ = _states(3, 9, count=20, prismatic_last=True)
    arm = cf.closed_form_arm('scara_3dof')
    Db, Cb = arm.inertia(q.reshape(4, 5, 3)), arm.coriolis(q.reshape(4, 5, 3), dq.reshape(4, 5, 3))
    assert Db.shape == (4, 5, 3, 3) and Cb.shape == (4, 5, 3, 3)
    for k in range(20):
        np.testing.assert_array_equal(Db.reshape(20, 3, 3)[k], cf.scara_inertia(q[k]))
        np.testing.assert_array_equal(Cb.reshape(20, 3, 3)[k], cf.scara_coriolis(q[k], dq[k]))
    # the printed first row of eq. 48: C11 dq1 + C12 dq2 with C11 = -dq2 (m2 + 2 m3) l1 l2 s2,
    # C12 = -dq2 (m2/2 + m3) l1 l2 s2; and eq. 24's Coriolis row of the planar arm
    s2 = np.sin(q[:, 1])
    row1 = (-dq[:, 1] * (0.8 + 1.0) * 0.8 * s2 * dq[:, 0] - dq[:, 1] * 0.9 * 0.8 * s2 * dq[:, 1])
    np.testing.assert_allclose(np.einsum('kj,kj->k', arm.coriolis(q, dq)[:, 0, :], dq), row1,
                               atol=1e-12)
    qp, dqp = q[:, :2], dq[:, :2]
    h = 1.0 * 0.4 * 0.3 * np.sin(qp[:, 1])
    Cp = cf.planar_coriolis(qp, dqp)
    np.testing.assert_allclose(np.einsum('kij,kj->ki', Cp, dqp),
                               np.stack([-h * (dqp[:, 1] ** 2 + 2 * dqp[:, 0] * dqp[:, 1]),
                                         h * dqp[:, 0] ** 2], axis=1), atol=1e-12)
    fd = arm.forward_dynamics(q, dq, np.ones(3))
    np.testing.assert_allclose(np.einsum('kij,kj->ki', arm.inertia(q), fd) + arm.nonlinear(q, dq),
                               np.ones((20, 3)), atol=1e-12)


def test_closed_form_parameters():
    arm = cf.closed_form_arm('planar_2dof', m2=2.0, l1=0.5)
    q = np.array([0.0, 0.0])
    assert arm.inertia(q)[0, 0] == pytest.approx((1 + 2) * 0.25 + 2 * 0.09 + 2 * 2 * 0.5 * 0.3)
    assert arm.gravity(q)[1] == pytest.approx(9.81 * 2 * 0.3)
    with pytest.raises(ValueError, match='m3'):
        cf.closed_form_arm('planar_2dof', m3=1.0)
    with pytest.raises(ValueError, match='no closed form'):
        cf.closed_form_arm('puma')
    with pytest.raises(ValueError, match=r'\(\.\.\., 3\)'):
        cf.scara_inertia(np.zeros(2))


# ----------------------------------------------------------------- friction
def test_friction_eq49():
    f = load_model('scara_3dof').friction
    np.testing.assert_array_equal(f.viscous, [12.0] * 3)
    np.testing.assert_array_equal(f.coulomb, [0.2] * 3)
    assert f.static is None
    dq = np.array([-1.0, 0.0, 0.5])
    np.testing.assert_allclose(f.torque(dq), [-12.2, 0.0, 6.2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(load_model('scara_3dof').friction_torque(dq), [-12.2, 0.0, 6.2],
                               atol=1e-15)
    assert f.torque(np.zeros((4, 3))).shape == (4, 3)   # batch


def test_friction_eq2_stribeck():
    fr = Friction(viscous=[2.0, 2.0], coulomb=[0.2, 0.2], static=[0.5, 0.5],
                  stribeck_velocity=0.01)
    dq = np.array([0.01, -0.03])
    expect = [2 * 0.01 + (0.2 + 0.3 * math.exp(-1.0)), -(2 * 0.03 + 0.2 + 0.3 * math.exp(-3.0))]
    np.testing.assert_allclose(fr.torque(dq), expect, rtol=1e-14)
    np.testing.assert_array_equal(fr.torque([0.0, 0.0]), [0.0, 0.0])   # sgn(0) = 0
    # limits: tiny velocity -> Fs, large -> Fd + viscous
    assert fr.torque([1e-12, 1e-12])[0] == pytest.approx(0.5, abs=1e-9)
    assert fr.torque([10.0, 10.0])[0] == pytest.approx(20.2, abs=1e-12)
    np.testing.assert_array_equal(fr.breakaway, [0.5, 0.5])
    m = load_model('planar_2dof').with_friction(fr)
    np.testing.assert_allclose(m.friction_torque(dq), expect, rtol=1e-14)


def test_friction_validation_and_value_semantics():
    assert Friction.none(3) == Friction(np.zeros(3), np.zeros(3))
    assert Friction.none(3) != Friction(np.zeros(3), np.full(3, 0.1))
    assert hash(Friction.none(2)) == hash(Friction([0, 0], [0, 0]))
    np.testing.assert_array_equal(Friction(12.0, [0.2, 0.2, 0.2]).viscous, [12.0] * 3)
    with pytest.raises(ModelError, match='must have 3 entries'):
        Friction([1.0, 1.0], [0.1, 0.1, 0.1])
    with pytest.raises(ModelError, match='>= 0'):
        Friction([1.0, -1.0], [0.1, 0.1])
    with pytest.raises(ModelError, match='stribeck_velocity'):
        Friction([1.0], [0.1], static=[0.2], stribeck_velocity=0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        Friction.none(2).viscous = np.ones(2)
    with pytest.raises(ValueError):
        Friction.none(2).viscous[0] = 1.0   # read-only arrays
    with pytest.raises(ModelError, match='joints'):
        load_model('scara_3dof').with_friction(Friction.none(2))


# ----------------------------------------------------------------- model API
def test_builtin_metadata():
    p = load_model('planar_2dof')
    assert p.name == 'planar_2dof' and p.n == 2 and p.joint_names == ('joint1', 'joint2')
    assert p.gravity_acceleration == 9.81 and p.friction == Friction.none(2)
    assert p.joint_types == ('revolute', 'revolute')
    np.testing.assert_array_equal(p.position_lower, [-1000, -1000])
    s = load_model('scara_3dof')
    assert s.n == 3 and s.joint_names == ('joint1', 'joint2', 'joint3')
    assert s.gravity_acceleration == 9.8
    assert s.joint_types == ('revolute', 'revolute', 'prismatic')
    np.testing.assert_array_equal(s.position_lower, [-1000, -1000, -1])
    np.testing.assert_array_equal(s.position_upper, [1000, 1000, 1])
    # the papers' arms have no torque limit (effort="0" in their URDFs: none)
    assert np.all(np.isinf(s.effort_limits)) and np.all(np.isinf(p.effort_limits))
    np.testing.assert_allclose(s.pin_model.gravity.linear, [0, 0, -9.8])
    assert set(BUILTIN_MODELS) == {'planar_2dof', 'scara_3dof'}


def test_from_urdf_with_options_and_path_spec(tmp_path):
    path = builtin_urdf_path('planar_2dof')
    m = ArmModel.from_urdf(path, name='p', gravity=3.0, friction=Friction([1, 1], [0, 0]))
    assert m.name == 'p' and m.gravity_acceleration == 3.0
    np.testing.assert_allclose(m.gravity([0.0, 0.0]), [3.0 * (2 * 0.4 + 0.3), 3.0 * 0.3])
    by_path = load_model(path)
    assert by_path.name == 'planar_2dof' and by_path.gravity_acceleration == 9.81
    # the original is unchanged (immutable, own Pinocchio model copy)
    np.testing.assert_allclose(load_model('planar_2dof').gravity([0.0, 0.0])[1], 9.81 * 0.3)
    with pytest.raises(AttributeError):
        m.n = 3


def test_load_model_errors(tmp_path):
    with pytest.raises(ModelError, match=r"unknown model 'puma560'.*planar_2dof"):
        load_model('puma560')
    missing = tmp_path / 'nope.urdf'
    with pytest.raises(ModelError, match=r'not found.*nope\.urdf'):
        load_model(str(missing))
    bad = tmp_path / 'bad.urdf'
    bad.write_text('<robot name="x"><link name="a"></robot')
    with pytest.raises(ModelError, match='bad.urdf'):
        load_model(str(bad))
    floating = tmp_path / 'floating.urdf'  # continuous joints load (test_urdf_arms); floating not
    floating.write_text(open(builtin_urdf_path('planar_2dof')).read()
                        .replace('type="revolute"', 'type="floating"', 1))
    with pytest.raises(ModelError, match='only revolute, continuous and prismatic'):
        load_model(str(floating))
    with pytest.raises(ModelError, match='gravity'):
        ArmModel.from_urdf(builtin_urdf_path('planar_2dof'), gravity=float('nan'))
    with pytest.raises(ModelError, match='unknown builtin'):
        builtin_urdf_path('nope')


def test_nominal_model_scales_each_term():
    base = load_model('scara_3dof')
    sc = ModelScale(inertia=0.8, coriolis=1.2, gravity=0.9, friction=0.5)
    nom = base.scaled(sc)
    assert isinstance(nom, NominalModel) and nom.n == 3 and nom.joint_names == base.joint_names
    arm = cf.closed_form_arm('scara_3dof')
    data = nom.create_data()
    q, dq, _ = _states(3, 21, count=20, prismatic_last=True)
    for k in range(20):
        np.testing.assert_allclose(nom.inertia(q[k], data), 0.8 * arm.inertia(q[k]), atol=TOL)
        np.testing.assert_allclose(nom.coriolis(q[k], dq[k], data),
                                   1.2 * arm.coriolis(q[k], dq[k]), atol=TOL)
        np.testing.assert_allclose(nom.gravity(q[k], data), 0.9 * arm.gravity(q[k]), atol=TOL)
        np.testing.assert_allclose(nom.nonlinear(q[k], dq[k], data),
                                   1.2 * arm.coriolis(q[k], dq[k]) @ dq[k]
                                   + 0.9 * arm.gravity(q[k]), atol=TOL)
        np.testing.assert_allclose(nom.friction_torque(dq[k]),
                                   0.5 * (12 * dq[k] + 0.2 * np.sign(dq[k])), atol=TOL)
    same = base.scaled(ModelScale(1.0, 0.7, 0.7, 1.0))
    np.testing.assert_allclose(same.nonlinear(q[0], dq[0]),
                               0.7 * (arm.coriolis(q[0], dq[0]) @ dq[0] + arm.gravity(q[0])),
                               atol=TOL)
    with pytest.raises(ModelError, match='inertia'):
        ModelScale(inertia=-1.0)


def test_methods_accept_lists_and_return_fresh_arrays():
    m = load_model('scara_3dof')
    D1 = m.inertia([0.1, 0.2, 0.3])
    D2 = m.inertia([0.1, 1.2, 0.3])
    assert D1[0, 0] != D2[0, 0]          # D1 was not overwritten by the second call
    assert m.gravity([0, 0, 0]).shape == (3,)
