"""The discrete TVSL's online inertia estimate (core/inertia_estimate.py): on synthetic steps
whose lumped error is known, and in paper 000's closed loop one period late."""
import numpy as np

from tvsl_control.core.inertia_estimate import BOUNDS, QUIET_STEP, InertiaScale
from tvsl_control.core.observer import LumpedObserver
from tvsl_control.core.params import build_law, build_plant
from tvsl_control.core.scenario import load_scenario
from tvsl_control.core.sim import simulate

T = 2e-3


def _feed(est, steps, theta, D, n, disturbance, held_none=(), jumps_until=None):
    """Drive `est` with velocities whose steps need known accelerations: the torque held is
    what a plant with inertia (1 + theta) D, bias n and disturbance d(t) needed for them."""
    rng = np.random.default_rng(7)
    dq = np.zeros(2)
    a = None  # the acceleration held over the step that ends at t
    for k in range(steps):
        t = k * T
        held = None if a is None or k in held_none else \
            (1.0 + theta) * D.dot(a) + n + disturbance(t - T)
        est.update(t, dq, D, n, held)
        if k % 25 == 0 and (jumps_until is None or k < jumps_until):  # (the corners)
            a = rng.uniform(-4.0, 4.0, 2)
        dq = dq + T * a
    return est


def test_recovers_one_factor_under_a_smooth_disturbance():
    """w = theta D^ a + d(t): g = 1 + theta to 1e-4 with a 0.4 N m, 5 rad/s disturbance (its
    step changes are 4e-3 N m against the acceleration jumps' ~0.1-1 N m)."""
    D = np.array([[0.7, 0.1], [0.1, 0.2]])
    n = np.array([1.0, -0.5])
    for theta in (-0.5, -0.2, 0.25, 1.0):
        est = _feed(InertiaScale(), 600, theta, D, n, lambda t: 0.4 * np.cos(5.0 * t) + 0.3)
        assert abs(est.g - (1.0 + theta)) < 1e-4, (theta, est.g)


def test_quiet_steps_and_unknown_torques_change_nothing():
    """Constant acceleration (no jump) carries no information: g stays where the last jump put
    it; a step whose torque is not known (None) is not used, nor the one after it; g is kept
    within BOUNDS."""
    D, n = np.eye(2), np.zeros(2)
    est = _feed(InertiaScale(), 30, -0.5, D, n, lambda t: 0.0)   # jumps at k = 0 and 25
    assert abs(est.g - 0.5) < 1e-9
    # the same start, then 270 steps at a constant acceleration under a drifting offset
    drift = _feed(InertiaScale(), 30, -0.5, D, n, lambda t: 0.2 * t)
    quiet = _feed(InertiaScale(), 300, -0.5, D, n, lambda t: 0.2 * t, jumps_until=30)
    assert quiet.g == drift.g and abs(drift.g - 0.5) < 1e-3
    fresh = _feed(InertiaScale(), 60, 9.0, D, n, lambda t: 0.0)
    assert fresh.g == BOUNDS[1]
    skipped = _feed(InertiaScale(), 26, -0.5, D, n, lambda t: 0.0, held_none=set(range(26)))
    assert skipped.g == 1.0


def test_closed_loop_one_period_late_finds_the_inertia_within_20_ms():
    """README: paper 000's example, d = 1, D^/D = 2, the defaults: g within 0.02 % of 0.5
    after 20 ms, and it stays within 3 % over the run (measured: 2 % at 2 s, where the motion's
    corners are past and d(t) alone moves the fit)."""
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    law = build_law({**sc.controller, 'law': 'tvsl_discrete', 'command_delay': 1,
                     'model_scale.inertia': 2.0}, q_start=setup.q0)
    seen = []
    step = law.step

    def spy(t, q, dq, applied=None):
        out = step(t, q, dq, applied)
        seen.append((t, law.inertia.g))
        return out
    law.step = spy
    simulate(setup.model, law, sample_time=T, duration=3.0, q0=setup.q0, dq0=setup.dq0,
             disturbance=setup.disturbance, command_delay=1)
    g = dict((round(t / T), x) for t, x in seen)
    assert abs(g[10] / 0.5 - 1.0) < 2e-4, g[10]
    assert max(abs(x / 0.5 - 1.0) for k, x in g.items() if k >= 10) < 0.03


def test_a_step_whose_acceleration_barely_changes_is_not_the_first_fit():
    """While the acceleration holds still the step change of the lumped error is d(t)'s. Here
    D = 1.5 D^ and d(t) steps by -1.4 dr against a wobble of the acceleration of 0.05 % of it:
    as the fit's first pair that would give g = 1 + 0.5 - 1.4 = 0.1 (clipped to 0.25). Its |dr|
    is below 1 % of |r| (QUIET_STEP), so it is skipped and g stays 1; the next jump of the
    acceleration (d(t) still) gives g = 1.5 at once."""
    est = InertiaScale()
    D, n = np.diag([0.8, 0.3]), np.array([0.2, -0.1])
    base = np.array([2.0, 1.0])
    wobble = 1e-3 * np.array([1.0, 1.0])
    dq, d = np.zeros(2), np.zeros(2)
    est.update(0.0, dq, D, n, None)
    accs = [base + k * wobble for k in range(4)] + [base + np.array([1.0, -2.0])]
    for k, a in enumerate(accs, start=1):
        if 1 < k < len(accs):
            d = d - 1.4 * D.dot(wobble)   # d(t) steps against the wobble's dr = D^ wobble
        dq = dq + T * a
        est.update(k * T, dq, D, n, 1.5 * D.dot(a) + n + d)
        if k < len(accs):
            assert est.g == 1.0, k
    r, dr = D.dot(accs[1]), D.dot(wobble)
    assert float(dr.dot(dr)) < QUIET_STEP * float(r.dot(r))  # the rule that skipped them
    assert abs(est.g - 1.5) < 1e-9


def test_observer_rescale_forgets_the_samples_and_rescales_the_last_state():
    """LumpedObserver.rescale(f): the kept samples (which hold the old D^'s share of the error)
    are dropped, and the last state's D^ is multiplied by f, so the next sample is the new
    model's: w = u - n^ - f D^ a."""
    obs = LumpedObserver(T, window=4, horizon=1.0)
    D, n = np.diag([2.0, 1.0]), np.array([0.5, -0.5])
    dq = np.zeros(2)
    a = np.array([1.0, -1.0])
    for k in range(4):
        obs.update(k * T, dq, D, n, np.array([3.0, 1.0]) if k else None)
        dq = dq + T * a
    assert obs.samples().shape[0] == 3
    obs.rescale(1.5)
    assert obs.estimate() is None
    got = obs.update(4 * T, dq, 1.5 * D, n, np.array([3.0, 1.0]))
    want = np.array([3.0, 1.0]) - n - 1.5 * D.dot(a)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert obs.samples().shape[0] == 1
