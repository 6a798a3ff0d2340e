"""The law step's fast paths (issue 13) against the array expressions they stand for.

The discrete TVSL's per-joint float arithmetic, the observer's newest-first block and the
effort limit's in-limits shortcut must give the numbers of the plain numpy expressions bit for
bit (IEEE +, -, *, / on Python floats are numpy's on float64 elements, in the same order): the
comparisons are exact (`tobytes`), on random states with NaN, +-0 and zero velocities.
"""
import math

import numpy as np
import pytest

from benchmarks.law_figures import LAWS, SEVEN_JOINT_ARMS, arm_case
from tvsl_control.core.control.law import EffortLimit
from tvsl_control.core.control.observer import LumpedObserver, line_taps
from tvsl_control.core.params.tables import build_law, controller_model
from tvsl_control.core.dynamics.joint_view import JointView
from tvsl_control.core.sim.loop import simulate

T = 0.002


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _states(rng, n, count):
    """Random (q, dq) with exact zeros, -0.0 and NaN velocities mixed in."""
    for k in range(count):
        q = rng.normal(0.0, 0.4, n)
        dq = rng.normal(0.0, 1.0, n)
        if k % 5 == 0:
            dq[k % n] = 0.0
        if k % 7 == 0:
            dq[(k + 1) % n] = -0.0
        if k % 17 == 0:
            dq[:] = 0.0
        if k % 23 == 22:
            dq[k % n] = math.nan
        yield q, dq


def _started(values, q0):
    """(law built as smc_controller builds it, started at rest at q0, q0, n)."""
    model = controller_model(values)
    n = model.n
    if isinstance(model, JointView):
        model.lock(q0[n:])
    law = build_law(values, model=model, q_start=q0[:n])
    law.start(0.0, q0[:n], np.zeros(n))
    return law, q0, n


def _arm_law(label, law_name):
    spec = next(a for a in SEVEN_JOINT_ARMS if a[0] == label)
    return _started(*arm_case(*spec[1:], law_name))


def test_effort_limit_equals_the_clip_bit_for_bit():
    lim = np.array([87.0, 87.0, 12.0, np.inf, 12.0, 5.0, 0.5])
    sat = EffortLimit(lim, lim.size)
    rng = np.random.default_rng(11)
    cases = [rng.normal(0.0, s, lim.size) for s in (0.1, 3.0, 30.0) for _ in range(100)]
    cases += [lim.copy(), -lim, np.nextafter(lim, np.inf), np.full(lim.size, -0.0),
              np.array([np.nan, 0.0, -0.0, 1e308, -1e308, np.inf, -np.inf])]
    for u in cases:
        u = np.where(np.isinf(u) & np.isinf(lim), 1e300, u)
        clipped = np.minimum(np.maximum(u, -lim), lim)  # the definition: np.clip, NaN kept
        got, flags = sat(u.copy())
        assert _same(got, clipped)
        assert _same(flags, clipped != u)  # a NaN counts as saturated, as before


def test_observer_block_equals_the_line_through_the_last_samples():
    """update/estimate/copy_from against the definition: the taps of the m newest samples
    (newest first) times those samples as one array, across wrap-arounds, gaps and resets."""
    rng = np.random.default_rng(5)
    n = 7
    for window, bw in ((6, math.inf), (3, 300.0), (1, math.inf), (12, math.inf)):
        obs = LumpedObserver(T, bw, window, 1.0)
        kept = []  # the reference: filtered samples, newest first
        prev = None
        t = 0.0
        for k in range(120):
            t += T if k % 37 else 3 * T  # a skipped state now and then: the history restarts
            dq, D = rng.normal(size=n), rng.normal(size=(n, n))
            nh, held = rng.normal(size=n), rng.normal(size=n)
            if k == 60:
                obs.reset()
                kept, prev = [], None
            got = obs.update(t, dq, D, nh, held)
            if prev is not None:
                n_p, D_p, dq_p, t_p = prev
                dt = t - t_p
                w = held - n_p - D_p.dot((dq - dq_p) / dt)
                if abs(dt - T) > 0.5 * T:
                    kept = []
                if kept and obs.beta != 1.0:
                    w = kept[0] + obs.beta * (w - kept[0])
                kept = [w] + kept[:window - 1]
            prev = (nh, D, dq, t)
            if not kept:
                assert got is None
                continue
            m = len(kept)
            want = kept[0] if m == 1 else line_taps(m, 1.0).dot(np.array(kept))
            assert _same(got, want), (window, k)
        other = LumpedObserver(T, bw, max(1, window - 2), 1.0)
        other.copy_from(obs)
        m = min(len(kept), other.window)
        want = None if m == 0 else (kept[0] if m == 1 else
                                    line_taps(m, 1.0).dot(np.array(kept[:m])))
        assert (other.estimate() is None) if want is None else _same(other.estimate(), want)


def _discrete_expected(law, t, q, dq, w):
    """The discrete TVSL's s and u as the module docstring writes them, on arrays, over the
    hold the law measured at this step."""
    D, n_hat = law._dynamics(q, dq)
    if law.inertia is not None:  # the estimate's g D^ (g after the step's own update)
        D = D * law.inertia.g
    tau = t - law.t0
    q_d, dq_d, _ = law.reference(tau)
    c, _ = law.slope(tau)
    # a command held L periods (the law's measured hold, core/control/delay.py HoldLength): steered
    # onto the line over those L periods, s(k+L) = rho^L s(k)
    L = law.hold.value
    T_ = L * law.T
    rho = law._rho ** L if L != 1.0 else law._rho
    c1, _ = law.slope(tau + T_)
    s = (dq - dq_d) + c * (q - q_d)
    a = -(dq - dq_d + c1 * (q + T_ * dq - q_d) - rho * s) / (T_ + 0.5 * c1 * T_ * T_)
    u = D.dot(a) + n_hat
    if w is not None:
        u = u + w
    u, _ = law.saturate(u)
    return s, u


@pytest.mark.parametrize('arm', [a[0] for a in SEVEN_JOINT_ARMS] + ['paper000'])
def test_discrete_tvsl_float_arithmetic_equals_the_array_expressions(arm):
    """The step's float arithmetic against the array expressions, bit for bit, with the
    inertia estimate's g (random states put it anywhere in its bounds). A NaN velocity makes
    that step's torque NaN, and the law's record of it would make every later one NaN too (its
    observer takes its own torque for the one held): the law after a NaN state is a new one,
    so that the steps compared are not NaN against NaN."""
    def new_law():
        if arm == 'paper000':
            from tvsl_control.core.sim.scenario import load_scenario
            sc = load_scenario('paper000')
            return _started({**sc.controller, 'law': 'tvsl_discrete'},
                            np.array(sc.plant['initial_positions'], dtype=float))
        return _arm_law(arm, 'tvsl_discrete')
    law, q0, n = new_law()
    rng = np.random.default_rng(2)
    finite = scaled = 0
    for k, (q, dq) in enumerate(_states(rng, n, 400)):
        q = q0[:n] + q
        t = k * T if k < 300 else 5.0 + k * T  # rotating lines, then the final ones
        out = law.step(t, q, dq)
        # the estimate the step used is the observer's after its update; replay it
        w = law.observer.estimate()
        s, u = _discrete_expected(law, t, q, dq, w)
        assert _same(out.s, s), k
        assert _same(out.u, u), k
        finite += bool(np.all(np.isfinite(out.u)))
        scaled += law.inertia.g != 1.0
        if np.isnan(dq).any():
            law, q0, n = new_law()
    assert finite >= 380 and scaled >= 300, (finite, scaled)


@pytest.mark.parametrize('label', [a[0] for a in SEVEN_JOINT_ARMS])
def test_seven_joint_bench_cases_track_without_saturating(label):
    """The law-step figure times steps of sound motions: every law on each arm's case stays
    within its effort limits and ends near its reference (bounds: the DSMC laws' band of eq.
    17 at these gains is well below 1e-2 rad; the TVSL lines have e(2 s) = e(t_f) exp(-c_f
    (2 - t_f)) of the 0.5 rad start, < 0.1 rad)."""
    spec = next(a for a in SEVEN_JOINT_ARMS if a[0] == label)
    for law in LAWS:
        values, q0 = arm_case(*spec[1:], law)
        model = controller_model(values)
        n = model.n
        if isinstance(model, JointView):
            model.lock(q0[n:])
        lw = build_law(values, model=model, q_start=q0[:n])
        r = simulate(model.base, lw, sample_time=T, duration=2.0, q0=q0[:n], substeps=1)
        assert np.all(np.isfinite(r.u)), law
        assert not r.saturated.any(), law
        bound = 1e-2 if law in ('dlsmc', 'dtsmc') else 0.1
        assert np.abs(r.q - r.q_d)[-1].max() < bound, law


@pytest.mark.parametrize('label', [a[0] for a in SEVEN_JOINT_ARMS])
def test_dtsmc_sliding_variable_is_eq38_on_random_states(label):
    """s(k) = e_v + lambda e_p^p of eq. (38), the odd root as `signed_power` (numpy) computes
    it, against DTSMC's per-joint float step: exactly where finite (signed zeros included),
    NaN where numpy gives NaN (a NaN's sign bit is not a number of the law)."""
    from tvsl_control.core.control.dsmc import signed_power
    law, q0, n = _arm_law(label, 'dtsmc')
    rng = np.random.default_rng(4)
    for k, (q, dq) in enumerate(_states(rng, n, 300)):
        t = k * T
        q = q0[:n] + q
        if k % 9 == 0:  # e_p exactly +-0 on a joint: the root's zero
            q_d = law.reference(t)[0]
            q[k % n] = q_d[k % n]
        out = law.step(t, q, dq)
        q_d, dq_d, _ = law.reference(t)
        want = (dq - dq_d) + law.lam * signed_power(q - q_d, law.p)
        finite = ~np.isnan(want)
        assert np.array_equal(np.isnan(out.s), ~finite), k
        assert _same(out.s[finite], want[finite]), k
