"""The discrete TVSL's online inertia estimate (core/control/inertia_estimate.py): on synthetic steps
whose lumped error is known, and in paper 000's closed loop one period late."""
import numpy as np

from tvsl_control.core.control.inertia_estimate import BOUNDS, QUIET_STEP, InertiaScale
from tvsl_control.core.control.observer import LumpedObserver
from tvsl_control.core.params.tables import build_law, build_plant
from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.core.sim.loop import simulate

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
        est = _feed(InertiaScale(T), 600, theta, D, n, lambda t: 0.4 * np.cos(5.0 * t) + 0.3)
        assert abs(est.g - (1.0 + theta)) < 1e-4, (theta, est.g)


def test_quiet_steps_and_unknown_torques_change_nothing():
    """Constant acceleration (no jump) carries no information: g stays where the last jump put
    it; a step whose torque is not known (None) is not used, nor the one after it; g is kept
    within BOUNDS."""
    D, n = np.eye(2), np.zeros(2)
    est = _feed(InertiaScale(T), 30, -0.5, D, n, lambda t: 0.0)   # jumps at k = 0 and 25
    assert abs(est.g - 0.5) < 1e-9
    # the same start, then 270 steps at a constant acceleration under a drifting offset
    drift = _feed(InertiaScale(T), 30, -0.5, D, n, lambda t: 0.2 * t)
    quiet = _feed(InertiaScale(T), 300, -0.5, D, n, lambda t: 0.2 * t, jumps_until=30)
    assert quiet.g == drift.g and abs(drift.g - 0.5) < 1e-3
    fresh = _feed(InertiaScale(T), 60, 9.0, D, n, lambda t: 0.0)
    assert fresh.g == BOUNDS[1]
    skipped = _feed(InertiaScale(T), 26, -0.5, D, n, lambda t: 0.0, held_none=set(range(26)))
    assert skipped.g == 1.0


def test_closed_loop_one_period_late_finds_the_inertia_within_20_ms():
    """docs/results.md: paper 000's example, d = 1, D^/D = 2, the defaults: g within 0.004 % of
    0.5 after 20 ms (held at its printed digits by test_doc_figures_results; here within
    0.02 %), and it stays within 3 % over the run (measured: 2 % at 2 s, where the motion's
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
    est = InertiaScale(T)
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


def test_a_non_finite_sample_or_a_lost_state_changes_nothing():
    """A NaN torque (one bad effort value) is skipped, not summed: in the sums it would stay
    for good (max/min do not clip a NaN) and every later torque would be NaN. A state lost
    (t advancing by 2 T) hides a command change: its sample is not the one torque `held` says,
    so no pair across it is fitted. Either way g ends where the clean steps put it."""
    D, n = np.eye(2), np.zeros(2)
    clean = _feed(InertiaScale(T), 60, -0.5, D, n, lambda t: 0.0)
    assert abs(clean.g - 0.5) < 1e-9
    est = InertiaScale(T)
    rng = np.random.default_rng(7)
    dq, a = np.zeros(2), None
    for k in range(60):
        held = None if a is None else 0.5 * D.dot(a) + n
        if k == 26:  # the step after an acceleration jump: a pair the fit takes
            held = np.array([np.nan, 0.0])
        est.update(k * T, dq, D, n, held)
        assert np.isfinite(est.g)
        if k % 25 == 0:
            a = rng.uniform(-4.0, 4.0, 2)
        dq = dq + T * a
    assert abs(est.g - 0.5) < 1e-9
    # a lost state whose step changed the torque: read as one step it would look like an
    # acceleration jump answered by the wrong torque (g = 0.48 from 1 on an exact model)
    gap = InertiaScale(T)
    dq = np.zeros(2)
    accs = {0: np.array([1.0, 1.0]), 1: np.array([3.0, -1.0]), 2: np.array([0.5, 2.0])}
    gap.update(0.0, dq, D, n, None)
    t = 0.0
    for k, a in accs.items():
        dq = dq + T * a
        t += T
        if k == 1:   # the state after this step is lost: the next one comes 2 T later
            continue
        held = D.dot(a if k != 2 else accs[2]) + n
        gap.update(t, dq, D, n, held)
    assert gap.g == 1.0


def _braked_first_step(period, estimate):
    """Paper 000's example at `period` with the first answer a period late (arm_sim's brakes
    hold the arm over the first step and report effort 0): g at the end and max |s| from the
    13th step on (as test_nodes' real-time test measures it)."""
    from tvsl_control.core.design import tvsl_lines as design
    sc = load_scenario('paper000').with_overrides(
        plant={'sample_time': period},
        controller={'law': 'tvsl_discrete', 'sample_time': period,
                    'tvsl.inertia_estimate': estimate})
    setup = build_plant(sc.plant)
    law = build_law(sc.controller, q_start=setup.q0)
    N = int(round(5.0 / period)) + 1
    delays = np.zeros(N, dtype=int)
    delays[0] = 1
    r = simulate(setup.model, law, sample_time=period, duration=5.0, q0=setup.q0,
                 dq0=setup.dq0, disturbance=setup.disturbance, command_delay=delays)
    assert np.all(r.u[0] == 0.0) and np.all(r.q[1] == r.q[0])  # the braked step
    q_d = np.array(sc.controller['target_positions'])
    lines = design.design_lines(r.q[0] - q_d, sc.controller['tvsl.v_max'],
                                sc.controller['tvsl.a_max'], sc.controller['tvsl.c_f'])
    A, t_f = np.array([d.A for d in lines]), np.array([d.t_f for d in lines])
    # the law's lines: they waited the braked period for the first command (late start)
    assert law.late_starts == 1
    t_l = np.maximum(r.t - period, 0.0)[:, None]
    c = np.where(t_l < t_f, A * t_l, np.array(sc.controller['tvsl.c_f']))
    s = r.dq + c * (r.q - q_d)
    return (law.inertia.g if law.inertia is not None else None), np.abs(s[13:]).max(axis=0)


def test_a_braked_first_step_is_not_a_sample():
    """The first answer late (what test_nodes' real-time test sees when the controller misses
    the first period): the brakes held the arm, not the zero torque arm_sim reports, so the
    step is not a sample -- not a bit of motion over it tells the law so. Read as one, it made
    the observer take G^ for a disturbance and the estimate g = 0.55 on an exact model for the
    rest of the motion (|s| 0.057 / 0.148 rad/s from the 13th step at T = 10 ms, the node
    test's bound 2e-2). With the step skipped the run is the ideal loop's: in-process at 10 ms
    |s| <= 3.6e-3 / 9.4e-3 there, with or without the estimate."""
    g, worst = _braked_first_step(0.01, True)
    assert abs(g - 1.0) < 0.01, g
    _, fixed = _braked_first_step(0.01, False)
    assert np.all(worst < 1e-2) and np.all(fixed < 1e-2), (worst, fixed)


def _swap_run(first, second, d, t_swap=0.5, duration=1.0):
    """Paper 000's example, the law built from `first`'s overrides, retuned at t_swap to
    `second`'s (new law, resume(old): what smc_controller does on `ros2 param set`); the
    largest step acceleration / a_max over the 0.1 s after the swap, and g at the end."""
    sc = load_scenario('paper000')
    setup = build_plant(sc.plant)
    base = {**sc.controller, 'law': 'tvsl_discrete', 'command_delay': d}

    class Swap:
        def __init__(self):
            self.law = build_law({**base, **first}, q_start=setup.q0)

        def start(self, *a):
            return self.law.start(*a)

        def step(self, t, q, dq, applied=None):
            if t_swap is not None and t >= t_swap and self.law.t0 is not None \
                    and not getattr(self, 'swapped', False):
                new = build_law({**base, **second}, q_start=setup.q0)
                new.resume(self.law)
                self.law, self.swapped = new, True
            return self.law.step(t, q, dq, applied)
    run = Swap()
    r = simulate(setup.model, run, sample_time=T, duration=duration, q0=setup.q0,
                 dq0=setup.dq0, disturbance=setup.disturbance, command_delay=d)
    i = int(round(t_swap / T))
    ddq = np.diff(r.dq, axis=0) / T
    peak = np.abs(ddq[i:i + 50]).max(axis=0) / np.asarray(sc.controller['tvsl.a_max'])
    return peak, (run.law.inertia.g if run.law.inertia is not None else None)


def test_a_retune_keeps_the_observer_and_the_estimate_in_the_same_units():
    """Retunes that `ros2 param set` makes mid-motion (both parameters are live), D^ = 2 D,
    d = 1:
    - the estimate turned off: the observer's memory was measured against g D^ and is now read
      against D^, so it forgets its samples (rescale): joint 1's peak acceleration after the
      swap as if it had been off throughout (0.55 a_max; 1.17 when carried as it was);
    - the model's inertia corrected to D^ = D: g D^ stays where the estimate had put it
      (g = 0.5 -> 1 at once; carried unchanged it stayed 0.5 for the rest of the run, now
      that the motion's corners that move the fit are past: an effective D^'/D of 0.5)."""
    off = {'tvsl.inertia_estimate': False}
    two = {'model_scale.inertia': 2.0}
    peak_swap, _ = _swap_run({**two, 'tvsl.inertia_estimate': True}, {**two, **off}, 1)
    peak_off, _ = _swap_run({**two, **off}, {**two, **off}, 1)
    assert peak_swap[0] < 1.1 * peak_off[0], (peak_swap, peak_off)
    _, g = _swap_run(two, {'model_scale.inertia': 1.0}, 1, duration=1.0)
    assert abs(g - 1.0) < 0.01, g


def test_a_joint_held_by_static_friction_is_broken_free():
    """Paper 000's arm near its target, no d(t), Coulomb friction the model knows exactly: the
    arm sticks (the state does not change by a bit) while the torque is below the breakaway,
    and the observer's growing sample of the friction is what breaks it free. Skipping those
    still steps as if braked left the arm where it started (3.0 N m, 3 mm off: 3000 of 3000
    steps still); forgetting the observer on g's drift since its last forget instead of on a
    step's change made the final error 13x (Coulomb 1.0 N m: 3.2e-4 against 2.5e-5 rad)."""
    q_d = np.array(load_scenario('paper000').controller['target_positions'])

    def run(coulomb, offset):
        sc = load_scenario('paper000').with_overrides(
            plant={'disturbance.amplitude': [0.0, 0.0], 'friction.coulomb': [coulomb] * 2,
                   'initial_positions': (q_d + offset).tolist()},
            controller={'law': 'tvsl_discrete', 'friction.coulomb': [coulomb] * 2})
        return sc.simulate(duration=6.0)
    r = run(1.0, 0.01)
    assert np.abs(r.q[-1] - r.q_d[-1]).max() < 1e-4
    stuck = run(3.0, 0.003)
    still = np.all(stuck.q[1:] == stuck.q[:-1], axis=1)
    assert np.abs(stuck.q[-1] - stuck.q[0]).max() > 1e-3 and still.mean() < 0.9, still.mean()
