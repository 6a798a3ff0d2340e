"""Where the plant step's error comes from, period by period (the closed-loop figure's case
against an adaptive step count).

Along a recorded closed-loop run, every period is integrated again from its recorded state
with its recorded torque: with 1, 2 and 4 fixed RK4 sub-steps, and with 16 as the reference.
The one-period (local) error is the largest joint's |dq - dq_16| at the period's end [rad/s
or m/s]; the run's deviation from the converged one grows with the sum of these (the table of
the figure: its ratios between sub-step counts are those of the sums).

A step that decides per period how many sub-steps to take can only win where the local error
is concentrated in a few violent periods: `oracle` is the best such a step could do at an
average cost of 1.25 RK4 steps a period (more than the 50x budget allows: 40 us a period, of
which a period at 1 sub-step already takes ~35 us, one RK4 step ~21 us of it), the 1/12 of the
periods with the largest error given 4 sub-steps (3 extra each) and the rest 1, chosen with
hindsight and without the cost of an error estimate. A third candidate is measured too: RK4
plus the exact linear tail, ``h sum_{k >= 4} (h J)^k / (k + 1)! f0`` per sub-step of length h,
with J the Jacobian of the state derivative at the period's start
(``pinocchio.computeABADerivatives``) and f0 the derivative at the sub-step's start: what RK4
misses of the linearised flow, i.e. of the stiff viscous mode of eq. 49 (rate ~60-170 1/s on
the SCARA's joint 2). Periods that start with a joint at rest or have a friction event take
the 4 fixed sub-steps there. Measurement only: the plant uses none of it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from tvsl_control.core.sim.integrate import Integrator
from tvsl_control.core.params.tables import build_plant


@dataclass(frozen=True)
class LocalError:
    """One-period errors of one way to step, over the periods of a run [rad/s | m/s]."""

    median: float
    p90: float
    total: float


@dataclass(frozen=True)
class StepErrorStudy:
    """`rk4[m]`: m fixed sub-steps; `tail[m]`: m RK4 sub-steps, each + the linear tail;
    `oracle`: the summed error of the hindsight choice of 1 or 4 sub-steps (module
    docstring); `stiff`: the largest |eigenvalue| of dq''/dq' (viscous term included) times T
    over the run."""

    rk4: dict
    tail: dict
    oracle: float
    stiff: float


def _summary(err) -> LocalError:
    e = np.asarray(err)
    return LocalError(float(np.median(e)), float(np.percentile(e, 90)), float(e.sum()))


def step_error_study(scenario, run, stride: int = 1) -> StepErrorStudy:
    """Local errors along `run` (a SimResult of `scenario` without command delay), every
    `stride`-th period."""
    setup = build_plant(scenario.plant)
    model = setup.model
    fr = model.friction
    if fr.static is not None:
        raise ValueError('step_error_study: eq. 49 friction only (no static / Stribeck term)')
    pm, n, T, dist = model.pin_model, model.n, setup.sample_time, setup.disturbance
    integ = Integrator(model)
    data = model.create_data()
    eye, zero = np.eye(n), np.zeros((n, n))
    fact = [1.0 / math.factorial(k + 1) for k in range(12)]
    rk4 = {m: [] for m in (1, 2, 4)}
    tail = {m: [] for m in (1, 2)}
    stiff = 0.0

    def torque(q, dq, u, t):
        tau = u - fr.viscous * dq - np.sign(dq) * fr.coulomb
        return tau if dist is None else tau - dist(t)

    def with_tail(q, dq, u, t, h, J):
        """One RK4 step of length h plus h sum_{k>=4} (h J)^k / (k+1)! f0; None on an event."""
        q1, dq1 = integ.step(q, dq, u, t, h, dist, 1)
        if integ.last_events:
            return None
        hJ = h * J
        f0 = np.concatenate([dq, pin.aba(pm, data, q, dq, torque(q, dq, u, t))])
        f = hJ @ hJ @ hJ @ hJ @ f0
        corr = np.zeros(2 * n)
        for j in range(4, 12):                       # |hJ| < 0.35: 8 terms reach rounding
            corr += fact[j] * f
            f = hJ @ f
        return q1 + h * corr[:n], dq1 + h * corr[n:]

    for k in range(0, len(run.t) - 1, stride):
        q, dq, u, t = run.q[k], run.dq[k], run.u[k], float(run.t[k])
        step = lambda m: integ.step(q, dq, u, t, T, dist, m)
        ref = step(16)[1]
        for m in rk4:
            rk4[m].append(np.max(np.abs(step(m)[1] - ref)))
        a_q, a_v, minv = pin.computeABADerivatives(pm, data, q, dq, torque(q, dq, u, t))
        minv = np.triu(minv) + np.triu(minv, 1).T
        a_v = a_v - minv * fr.viscous[None, :]     # tau depends on dq through the viscous term
        stiff = max(stiff, float(np.max(np.abs(np.linalg.eigvals(a_v)))) * T)
        J = np.block([[zero, eye], [a_q, a_v]])
        for m in tail:
            x = None if np.any(dq == 0.0) else (q, dq)
            for j in range(m):
                x = None if x is None else with_tail(*x, u, t + j * T / m, T / m, J)
            tail[m].append(rk4[4][-1] if x is None else np.max(np.abs(x[1] - ref)))
    e1, e4 = np.array(rk4[1]), np.array(rk4[4])
    worst = np.argsort(e1 - e4)[::-1][:len(e1) // 12]
    oracle = float(e1.sum() - e1[worst].sum() + e4[worst].sum())
    return StepErrorStudy({m: _summary(e) for m, e in rk4.items()},
                          {m: _summary(e) for m, e in tail.items()}, oracle, stiff)


def describe(studies: dict) -> str:
    """The closed-loop figure's paragraph on these studies ({scenario name: StepErrorStudy},
    'paper001_dlsmc' and 'paper001_dtsmc')."""
    dl, dt = studies['paper001_dlsmc'], studies['paper001_dtsmc']

    def ratio(st, x):
        return x / st.rk4[4].total
    return f"""
Why no per-period choice of the sub-step count (issue 13's adaptive idea), measured along the
4-sub-step runs (bench/step_error.py: every period integrated again from its recorded state and
torque, against 16 sub-steps; the error is the worst joint's |dq - dq_16| after one period):
the error of one RK4 step is spread over all periods, not gathered in a few violent ones.
DLSMC: median {dl.rk4[1].median:.1e}, p90 {dl.rk4[1].p90:.1e} rad/s at 1 sub-step, against
{dl.rk4[4].median:.1e} and {dl.rk4[4].p90:.1e} at 4 (DTSMC: {dt.rk4[1].median:.1e},
{dt.rk4[1].p90:.1e} against {dt.rk4[4].median:.1e}, {dt.rk4[4].p90:.1e}). Its source is in
every period: the stiff viscous mode of eq. 49 (|eigenvalue of dq''/dq'| T up to
{max(dl.stiff, dt.stiff):.2f}). Choosing 1 or 4 sub-steps per period with hindsight, at the 50x
budget (the worst 1/12 of the periods subdivided: 1.25 RK4 steps a period), would still sum
to {ratio(dl, dl.oracle):.0f}x (DLSMC) and {ratio(dt, dt.oracle):.0f}x (DTSMC) the 4-sub-step
error; one RK4 step plus the exact linear tail of the flow (the Jacobian from
`pinocchio.computeABADerivatives` at the period's start; periods with a friction event or a
joint at rest at 4 sub-steps) to {ratio(dl, dl.tail[1].total):.1f}x and
{ratio(dt, dt.tail[1].total):.1f}x; two sub-steps, each plus the tail, to
{ratio(dl, dl.tail[2].total):.2f}x and {ratio(dt, dt.tail[2].total):.2f}x, at more than half
the cost of four (far from 50x). So neither a per-period sub-step count nor the linear tail, at
about one RK4 step a period, reaches the default's accuracy: 50x there needs a cheaper RK4
stage (compiled code), not fewer of them.
"""
