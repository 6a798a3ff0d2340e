"""Plant integrator: invariants (energy, convergence order) and closed-form friction motions."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from tvsl_control.core.dynamics import closed_form as cf
from tvsl_control.core.sim.disturbance import Disturbance
from tvsl_control.core.sim.integrate import Integrator, SwitchEvent, step
from tvsl_control.core.dynamics.friction import Friction
from tvsl_control.core.dynamics.load import load_model

T = 0.002
M3, G = 0.5, 9.8          # SCARA joint 3: point mass [kg], gravity [m/s^2]
FV, FD = 12.0, 0.2        # eq. 49
HOLD3 = -M3 * G           # u3 that compensates G3 = -m3 g


def _energy_run(name, q0, v0, u, substeps, steps=2500):
    model = load_model(name)
    model = model.with_friction(Friction.none(model.n))
    arm = cf.closed_form_arm(name)
    data = model.create_data()
    u = np.asarray(u, float)

    def energy(q, dq):   # K + V - u.q: conserved for a constant u and no friction
        return arm.kinetic_energy(q, dq) + arm.potential_energy(q) - u @ q
    q, dq = np.array(q0, float), np.array(v0, float)
    E0 = energy(q, dq)
    worst = 0.0
    for k in range(steps):
        q, dq = step(model, data, q, dq, u, k * T, T, None, substeps)
        worst = max(worst, abs(energy(q, dq) - E0))
    return worst / abs(E0), np.abs(dq).max()


def test_energy_conserved_planar():
    """5 s at T = 2 ms, default 2 RK4 sub-steps of 1 ms, the arm swinging freely under gravity.

    RK4's local energy error is ~ (w h)^5 E with w the fastest rate (here |dq| up to ~6 rad/s):
    (6e-3)^5 * 5000 sub-steps ~ 4e-8; we allow 1e-6 relative. The same run with 1 sub-step of
    2 ms must be ~16 times worse (4th order), which shows the drift measured is the
    integration error, not something that would hide a wrong model.
    """
    rel2, _ = _energy_run('planar_2dof', [0.3, 0.5], [1.0, -2.0], [0.0, 0.0], None)
    rel1, _ = _energy_run('planar_2dof', [0.3, 0.5], [1.0, -2.0], [0.0, 0.0], 1)
    assert rel2 < 1e-6
    assert 8.0 < rel1 / rel2 < 32.0


def test_energy_conserved_scara():
    """SCARA with joint 3 held by a constant force (energy K + V - u.q), 5 s: rates are slower
    (|dq| <= ~3 rad/s), tolerance 1e-9 relative (observed ~1e-11)."""
    rel, vmax = _energy_run('scara_3dof', [0.1, 0.5, 0.0], [2.0, -3.0, 0.5], [0, 0, HOLD3],
                            None)
    assert rel < 1e-9


def test_energy_decreases_with_friction():
    """Viscous + Coulomb friction, no torque: E = K + V never increases (up to RK4 error)."""
    model = load_model('scara_3dof')      # eq. 49 friction
    arm = cf.closed_form_arm('scara_3dof')
    data = model.create_data()
    u = np.array([0.0, 0.0, HOLD3])
    q, dq = np.array([0.1, 0.5, 0.0]), np.array([3.0, -4.0, 0.5])
    E = arm.kinetic_energy(q, dq) + arm.potential_energy(q) - u @ q
    for k in range(1000):
        q, dq = step(model, data, q, dq, u, k * T, T)
        E1 = arm.kinetic_energy(q, dq) + arm.potential_energy(q) - u @ q
        assert E1 <= E + 1e-12
        E = E1
    np.testing.assert_array_equal(dq, 0.0)     # all stopped and stuck after 2 s (~1.36 s)


def test_disturbance_sign_and_time():
    """D q'' + ... + d(t) = u: joint 3 (no friction, gravity held) obeys m3 q3'' = -d3(t)."""
    model = load_model('scara_3dof').with_friction(Friction.none(3))
    data = model.create_data()
    A, w, ph = 0.3, 7.0, 0.4
    dist = Disturbance([0.0, 0.0, A], [0.0, 0.0, w], [0.0, 0.0, ph])
    q, dq = np.zeros(3), np.array([0.0, 0.0, 0.1])
    t0 = 0.5
    for k in range(500):
        q, dq = step(model, data, q, dq, [0.0, 0.0, HOLD3], t0 + k * T, T, dist)
    t = 500 * T
    # q3'' = -(A/m3) cos(w s + ph), s = t0 + tau
    v_cf = 0.1 - A / (M3 * w) * (math.sin(w * (t0 + t) + ph) - math.sin(w * t0 + ph))
    q_cf = (0.1 * t + A / (M3 * w ** 2) * (math.cos(w * (t0 + t) + ph) - math.cos(w * t0 + ph))
            + A / (M3 * w) * math.sin(w * t0 + ph) * t)
    assert dq[2] == pytest.approx(v_cf, abs=1e-9)
    assert q[2] == pytest.approx(q_cf, abs=1e-10)
    np.testing.assert_array_equal(dq[:2], 0.0)


def test_rk4_order_and_substeps_argument():
    model = load_model('planar_2dof')
    data = model.create_data()
    dist = Disturbance([0.3, 0.4], [10.0, 5.0])

    def run(ns):
        q, dq = np.array([0.2, 0.1]), np.array([0.5, -0.5])
        for k in range(100):
            q, dq = step(model, data, q, dq, [1.0, -0.5], k * 0.01, 0.01, dist, ns)
        return np.concatenate([q, dq])
    ref = run(64)
    e2, e4 = np.abs(run(2) - ref).max(), np.abs(run(4) - ref).max()
    assert 8.0 < e2 / e4 < 32.0


# ----------------------------------------------------------------- Coulomb: closed forms
def _joint3_free(v0, f, t):
    """Joint 3 with gravity held, sliding with sgn(v) = sgn(v0): m3 v' = f - 12 v - 0.2 sgn."""
    s = math.copysign(1.0, v0)
    vinf = (f - FD * s) / FV
    k = FV / M3
    v = vinf + (v0 - vinf) * math.exp(-k * t)
    x = vinf * t + (v0 - vinf) * (1 - math.exp(-k * t)) / k
    return x, v


def test_coulomb_stop_time_and_stick():
    model = load_model('scara_3dof')
    integ = Integrator(model)
    v0 = 0.5
    a = FD / FV
    t_stop = math.log((v0 + a) / a) / (FV / M3)       # v(t) = (v0 + a) e^{-24 t} - a = 0
    x_stop = _joint3_free(v0, 0.0, t_stop)[0]
    q, dq = np.array([0.2, 0.3, 0.0]), np.array([0.0, 0.0, v0])
    u = np.array([0.0, 0.0, HOLD3])
    events = []
    for k in range(250):
        t = (k + 1) * T
        q, dq = integ.step(q, dq, u, k * T, T)
        events += integ.last_events
        np.testing.assert_array_equal(dq[:2], 0.0)       # joints 1, 2 never move
        np.testing.assert_array_equal(q[:2], [0.2, 0.3])
        if t < t_stop:
            x, v = _joint3_free(v0, 0.0, t)
            assert dq[2] == pytest.approx(v, abs=1e-8)
            assert q[2] == pytest.approx(x, abs=1e-10)
            assert dq[2] > 0
        else:
            assert dq[2] == 0.0                      # exactly stuck, no chattering
            assert q[2] == pytest.approx(x_stop, abs=1e-10)
    assert len(events) == 1
    ev = events[0]
    assert (ev.joint, ev.kind) == (2, 'stick')
    assert ev.t == pytest.approx(t_stop, abs=1e-8)


@pytest.mark.parametrize('f', [0.19, -0.19, 0.1])
def test_coulomb_force_below_level_stays_stuck(f):
    model = load_model('scara_3dof')
    integ = Integrator(model)
    q0 = np.array([0.2, 0.3, 0.05])
    q, dq = q0.copy(), np.zeros(3)
    for k in range(200):
        q, dq = integ.step(q, dq, [0.0, 0.0, HOLD3 + f], k * T, T)
        assert integ.last_events == ()
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(dq, 0.0)


@pytest.mark.parametrize('f', [0.3, -0.5, 0.2001])
def test_coulomb_breakaway_closed_form(f):
    """Above 0.2 N the mass breaks away at once with m3 q3'' = f - 0.2 sgn(f) - 12 q3'."""
    model = load_model('scara_3dof')
    integ = Integrator(model)
    q, dq = np.array([0.2, 0.3, 0.0]), np.zeros(3)
    q, dq = integ.step(q, dq, [0.0, 0.0, HOLD3 + f], 0.0, T)
    assert integ.last_events == (SwitchEvent(0.0, 2, 'breakaway'),)
    for k in range(1, 100):
        q, dq = integ.step(q, dq, [0.0, 0.0, HOLD3 + f], k * T, T)
        assert integ.last_events == ()
    t = 100 * T
    s = math.copysign(1.0, f)
    vinf = (f - FD * s) / FV
    k_ = FV / M3
    assert dq[2] == pytest.approx(vinf * (1 - math.exp(-k_ * t)), abs=1e-10)
    assert q[2] == pytest.approx(vinf * (t - (1 - math.exp(-k_ * t)) / k_), abs=1e-11)
    # initial acceleration (f - 0.2 sgn f) / m3 over a tiny step
    q1, dq1 = integ.step(np.zeros(3), np.zeros(3), [0.0, 0.0, HOLD3 + f], 0.0, 1e-6)
    assert dq1[2] / 1e-6 == pytest.approx((f - FD * s) / M3, rel=1e-4)


def test_coulomb_reversal_without_chatter():
    """Moving up against a larger force: decelerates, reverses once at the closed-form time."""
    model = load_model('scara_3dof')
    integ = Integrator(model)
    v0, f = 0.3, -1.0
    # phase 1 (v > 0): m3 v' = f - 12 v - 0.2 ; phase 2 (v < 0): m3 v' = f - 12 v + 0.2
    vinf1 = (f - FD) / FV
    k_ = FV / M3
    t_rev = math.log((v0 - vinf1) / (-vinf1)) / k_
    x_rev = _joint3_free(v0, f, t_rev)[0]
    q, dq = np.zeros(3), np.array([0.0, 0.0, v0])
    signs, events = [], []
    for k in range(150):
        t = (k + 1) * T
        q, dq = integ.step(q, dq, [0.0, 0.0, HOLD3 + f], k * T, T)
        events += integ.last_events
        signs.append(np.sign(dq[2]))
        if t < t_rev:
            x, v = _joint3_free(v0, f, t)
        else:
            vinf2 = (f + FD) / FV
            tau = t - t_rev
            v = vinf2 * (1 - math.exp(-k_ * tau))
            x = x_rev + vinf2 * (tau - (1 - math.exp(-k_ * tau)) / k_)
        assert dq[2] == pytest.approx(v, abs=1e-8)
        assert q[2] == pytest.approx(x, abs=1e-10)
    assert np.count_nonzero(np.diff(signs)) == 1          # one sign change, never zero
    assert [(e.joint, e.kind) for e in events] == [(2, 'reverse')]
    assert events[0].t == pytest.approx(t_rev, abs=1e-8)


def test_static_friction_stribeck_breakaway():
    """Eq. 2 with Fs = 0.5 > Fd = 0.2: a force of 0.4 N does not break away, 0.6 N does, with
    initial acceleration (0.6 - Fs) / m3."""
    fr = Friction(viscous=FV, coulomb=[FD] * 3, static=[0.5] * 3, stribeck_velocity=0.01)
    model = load_model('scara_3dof').with_friction(fr)
    integ = Integrator(model)
    q, dq = np.zeros(3), np.zeros(3)
    for k in range(50):
        q, dq = integ.step(q, dq, [0.0, 0.0, HOLD3 + 0.4], k * T, T)
    np.testing.assert_array_equal(dq, 0.0)
    h = 1e-6
    _, dq1 = integ.step(np.zeros(3), np.zeros(3), [0.0, 0.0, HOLD3 + 0.6], 0.0, h)
    assert dq1[2] / h == pytest.approx((0.6 - 0.5) / M3, rel=1e-3)
    assert integ.last_events == (SwitchEvent(0.0, 2, 'breakaway'),)


def test_coupled_stick_then_centripetal_breakaway():
    """Joint 1 driven from rest, joint 2 held by its Coulomb friction until the holding force
    lambda_2 = -(D21 q1'' + h q1'^2) (from the closed form, joint 2 fixed) reaches -0.2 N m."""
    model = load_model('scara_3dof')
    integ = Integrator(model)
    q2 = 2.35
    u1 = 10.0
    arm = cf.closed_form_arm('scara_3dof')
    D = arm.inertia(np.array([0.0, q2, 0.0]))
    D11, D21 = D[0, 0], D[1, 0]
    hh = 1.0 * 0.8 * (0.4 + 0.5) * math.sin(q2)
    vinf = (u1 - FD) / FV
    k_ = FV / D11

    def v1(t):
        return vinf * (1 - math.exp(-k_ * t))

    def a1(t):
        return vinf * k_ * math.exp(-k_ * t)

    def lam2(t):
        return -(D21 * a1(t) + hh * v1(t) ** 2)
    assert abs(lam2(0.0)) < FD                      # joint 2 holds at first
    t_b = brentq(lambda t: lam2(t) + FD, 0.0, 2.0)  # breakaway, lambda_2 = -0.2
    q, dq = np.array([0.0, q2, 0.0]), np.zeros(3)
    u = np.array([u1, 0.0, HOLD3])
    events = []
    for k in range(int(t_b / T) + 20):
        t = (k + 1) * T
        q, dq = integ.step(q, dq, u, k * T, T)
        events += integ.last_events
        if t < t_b:
            assert dq[1] == 0.0 and q[1] == q2
            assert dq[0] == pytest.approx(v1(t), abs=1e-8)
    kinds = [(e.joint, e.kind) for e in events]
    assert kinds == [(0, 'breakaway'), (1, 'breakaway')]
    assert events[1].t == pytest.approx(t_b, abs=1e-7)
    assert dq[1] < 0                                    # slides the way lambda_2 pushes
    assert dq[2] == 0.0


def test_no_chatter_with_oscillating_force_below_level():
    model = load_model('scara_3dof')
    dist = Disturbance([0.15, 0.15, 0.15], [40.0, 31.0, 57.0])
    data = model.create_data()
    q0 = np.array([0.1, -0.4, 0.2])
    q, dq = q0.copy(), np.zeros(3)
    for k in range(300):
        q, dq = step(model, data, q, dq, [0.0, 0.0, HOLD3], k * T, T, dist)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(dq, 0.0)


def test_step_function_api():
    model = load_model('scara_3dof')
    data = model.create_data()
    q, dq, u = np.array([0.1, 0.2, 0.0]), np.array([0.3, -0.2, 0.1]), np.array([1.0, 0.5, -4.0])
    q1, dq1 = step(model, data, q, dq, u, 0.0, T)
    q2, dq2 = Integrator(model).step(q, dq, u, 0.0, T)
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(dq1, dq2)
    q3, dq3 = step(model, None, list(q), list(dq), list(u), 0.0, T)    # shared scratch, lists
    np.testing.assert_array_equal(q1, q3)
    assert q1 is not q and dq1 is not dq
    np.testing.assert_array_equal(q, [0.1, 0.2, 0.0])    # inputs untouched
    qs, dqs = step(model, data, q, np.zeros(3), np.zeros(3) + [0, 0, HOLD3], 0.0, T)
    assert qs is not q                                   # fresh arrays even when nothing moves
    with pytest.raises(ValueError, match='shape'):
        step(model, data, q[:2], dq, u, 0.0, T)
    with pytest.raises(ValueError, match='T must be'):
        step(model, data, q, dq, u, 0.0, 0.0)
    with pytest.raises(ValueError, match='substeps'):
        step(model, data, q, dq, u, 0.0, T, None, 0)


# ---------------------------------------------------------------------- many joints (issue 25)
@pytest.mark.parametrize('spec', ['example-robot-data/ur_description/urdf/ur5_robot.urdf',
                                  'example-robot-data/tiago_description/robots/tiago.urdf'])
def test_the_vector_rk4_of_many_joints_gives_the_bits_of_the_per_joint_one(spec, monkeypatch):
    """From integrate.VECTOR_FROM joints on the smooth RK4 runs in numpy, below it on Python
    floats per joint: the same operations in the same order, so the same states bit for bit,
    with viscous friction and a disturbance, or neither."""
    from tvsl_control.core.sim import integrate
    base = load_model(spec)
    n = base.n
    rng = np.random.default_rng(25)
    q0 = np.clip(rng.uniform(-1, 1, n), base.position_lower, base.position_upper)
    dq0, u = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
    for visc, dist in ((None, None), (0.3, Disturbance(np.full(n, 0.5), np.full(n, 3.0),
                                                         np.linspace(0, 1, n)))):
        model = base if visc is None else base.with_friction(Friction(np.full(n, visc),
                                                                      np.zeros(n)))
        out = []
        for first in (10 ** 6, 0):  # all per joint, all numpy
            monkeypatch.setattr(integrate, 'VECTOR_FROM', first)
            integ = Integrator(model)
            q, dq = q0, dq0
            for k in range(10):
                q, dq = integ.step(q, dq, u, k * 0.002, 0.002, dist, 4)
            out.append((q, dq))
        assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
        assert np.abs(out[0][0] - q0).max() > 1e-3, 'the state moved'


def test_hold_torque_is_the_critically_damped_hold_on_its_rows():
    """core.dynamics.position_hold.hold_torque from one RNEA: h_h - D_hh z_h on the held rows (0 elsewhere),
    and h - D z without rows, z = 2 w dq + w^2 (q - q_hold), as the formulas from NLE and CRBA."""
    from tvsl_control.core.dynamics.position_hold import hold_torque
    m = load_model('example-robot-data/baxter_description/urdf/baxter.urdf')
    rng = np.random.default_rng(3)
    q, dq, qh = rng.uniform(-0.5, 0.5, m.n), rng.uniform(-1, 1, m.n), rng.uniform(-0.1, 0.1, m.n)
    w = 50.0
    z = 2 * w * dq + w * w * (q - qh)
    h, D = m.nonlinear(q, dq), m.inertia(q)
    rows = np.arange(8, 19)
    want = np.zeros(m.n)
    want[rows] = h[rows] - D[np.ix_(rows, rows)] @ z[rows]
    got = hold_torque(m, m.create_data(), q, dq, qh, w, rows)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    assert np.all(got[:8] == 0.0)
    np.testing.assert_allclose(hold_torque(m, None, q, dq, qh, w), h - D @ z, rtol=1e-12,
                               atol=1e-9)
