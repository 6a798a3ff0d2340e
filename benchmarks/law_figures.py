"""Figures of the controller's compute: the law step on paper 001's 3-DOF SCARA (each law) and
on 7-joint URDF arms (each law, Panda through JointView and xArm7)."""
from __future__ import annotations

import numpy as np

from tvsl_control.core.dynamics.closed_form import closed_form_arm
from tvsl_control.core.params.tables import build_law, build_plant, controller_model
from tvsl_control.core.sim.scenario import load_scenario
from .harness import Result, Row, figure, median_p99, profile_text, time_calls

SCENARIO = 'paper001_dlsmc'
T = 0.002
LAWS = ('dlsmc', 'dtsmc', 'tvsl', 'tvsl_discrete')
# TVSL drives a set-point: the SCARA from paper 001's q(0) to this target, gamma = 1 N m
_TVSL = {'reference.type': 'setpoint', 'target_positions': [1.0, 0.5, 0.2], 'tvsl.gamma': [1.0]}


class ClosedFormNominal:
    """The controller's model with D, C, G from the closed-form numpy model
    (core/dynamics/closed_form.py) instead of Pinocchio, scaled like NominalModel: the baseline of the
    law-step figure. A ControllerModel (core/dynamics/interface.py): the laws only call its
    members."""

    def __init__(self, nominal):
        base = nominal.base
        self.base = base  # its limits (build_law reads the URDF's through it)
        self.n, self.name = base.n, base.name
        self.joint_names, self.joint_types = base.joint_names, base.joint_types
        self.effort_limits = base.effort_limits
        self.gravity_acceleration = base.gravity_acceleration
        self.scale = nominal.scale
        self.arm = closed_form_arm(base.name)
        self._friction = base.friction
        s = nominal.scale
        self._a, self._b, self._c, self._f = s.inertia, s.coriolis, s.gravity, s.friction

    def create_data(self):
        return None

    def inertia(self, q, data=None):
        return self._a * self.arm.inertia(q)

    def coriolis(self, q, dq, data=None):
        return self._b * self.arm.coriolis(q, dq)

    def gravity(self, q, data=None):
        return self._c * self.arm.gravity(q)

    def nonlinear(self, q, dq, data=None):
        return self._b * (self.arm.coriolis(q, dq) @ dq) + self._c * self.arm.gravity(q)

    def friction_torque(self, dq):
        return self._f * self._friction.torque(dq)

    def inertia_and_bias(self, q, dq, data=None):
        return self.inertia(q), self.nonlinear(q, dq) + self.friction_torque(dq)

    def inverse_dynamics(self, q, dq, ddq, data=None):
        """a D ddq + b C dq + c G, (n,) or (N, n) rows (the torque design's)."""
        mv = lambda M, v: np.einsum('...ij,...j->...i', M, v)  # noqa: E731
        return (self._a * mv(self.arm.inertia(q), ddq) + self._b * mv(self.arm.coriolis(q, dq), dq)
                + self._c * self.arm.gravity(q))


def _law_scenario(law: str):
    sc = load_scenario(SCENARIO)
    extra = {'law': law, **(_TVSL if law.startswith('tvsl') else {})}
    return sc.with_overrides(controller=extra)


def _step_samples(sc, model, states, passes: int) -> np.ndarray:
    """Per-call wall times [s] of law.step over the states of a closed-loop run."""
    t, q, dq = states
    setup = build_plant(sc.plant)
    out = []
    for _ in range(passes):
        law = build_law(sc.controller, model=model, q_start=setup.q0)
        law.start(0.0, q[0], dq[0])
        it = iter(range(len(t)))

        def one():
            k = next(it)
            law.step(t[k], q[k], dq[k])
        out.append(time_calls(one, samples=len(t), warmup=0))
    return np.concatenate(out)


@figure('law_step', title='Controller compute per step, 3-DOF SCARA, each law', order=10)
def law_step(ctx) -> Result:
    passes = 2 if ctx.quick else 6
    rows, prof = [], ''
    for law in LAWS:
        sc = _law_scenario(law)
        r = sc.simulate(2.0, substeps=1)          # realistic states for the law to answer
        states = (r.t, r.q, r.dq)
        nominal = controller_model(sc.controller)
        ours = _step_samples(sc, nominal, states, passes)
        base = _step_samples(sc, ClosedFormNominal(nominal), states, passes)
        med, p99 = median_p99(ours * 1e6)
        bmed, bp99 = median_p99(base * 1e6)
        rows.append(Row('law step', f'{law} (Pinocchio D^, C^, G^)', med, p99, 'us',
                        'same law, closed-form numpy D, C, G', bmed, bp99, '<= 15 us median',
                        med <= 15.0, samples=len(ours)))
        if law == 'dtsmc':
            setup = build_plant(sc.plant)
            lw = build_law(sc.controller, q_start=setup.q0)
            lw.start(0.0, r.q[0], r.dq[0])

            def steps(lw=lw, r=r):
                for _ in range(4):
                    for k in range(len(r.t)):
                        lw.step(r.t[k], r.q[k], r.dq[k])
            prof = profile_text(steps, top=10)
            parts = _dtsmc_parts(lw, r)
    b = BEFORE_LAW_STEP
    details = f"""
Method: `law.step(t, q, dq)` of a law built by `build_law` from `config/{SCENARIO}.yaml`
(paper 001's model errors D^ = 0.95 D, C^ = 0.8 C, G^ = 0.9 G, F^ = 0.95 F; the TVSL laws drive
the SCARA to the set-point {_TVSL['target_positions']} with gamma = 1 N m), timed call by call
with `perf_counter_ns` over the 1001 states of a 2 s closed-loop run of the same law, {passes}
passes. Baseline: the same law object with a controller model whose D, C, G come from
`core/dynamics/closed_form.py` (numpy) instead of Pinocchio.

What was changed, same numbers bit for bit (24 closed-loop scenario variants of papers 000 and
001 -- sub-steps, boundary layers, effort limits, delta_D, model scales, TVSL laws on the SCARA --
and the laws and models on random states, NaN and zero velocities included, compared before
and after). First: one fused Pinocchio call for D^ and C^ dq + G^ + F^ (`inertia_and_bias`),
the TVSL slope constant after t_f, no per-step `np.any` / `np.clip` / `np.where`, the output
built without the frozen dataclass's `__setattr__` (before that: dlsmc 19.2, dtsmc 26.3, tvsl
17.7, tvsl_discrete 19.8 us). Then, for this target: the DSMC step does its per-joint
arithmetic on Python floats (a numpy call on a 3-vector costs ~0.25 us, the same IEEE
operation on floats ~0.03 us) in numpy's order of operations, and keeps numpy only where
Python would not give the same bits: the odd roots (`np.power` is not libm's `pow`: they
differ in the last bit for ~5 % of arguments), the two matrix-vector products (BLAS sums in
another order than a Python loop) and Pinocchio; the sinusoid reference per joint with
`math.sin` / `math.cos` (numpy's float64 sin and cos are the C library's: no difference in 3e5
arguments); C^ dq + G^ + F^ of `inertia_and_bias` per joint on floats (all laws use it; ~1.3 us
less). Before these (same machine, this figure run three times on the old code alternating
with three runs on the new, load average about 1): dlsmc {b['dlsmc']}, dtsmc {b['dtsmc']}, tvsl
{b['tvsl']}, tvsl_discrete {b['tvsl_discrete']} us (median of the three), against dlsmc 9.7-10.2,
dtsmc 13.1-13.5, tvsl 10.7-11.2, tvsl_discrete 13.7-14.7 us in the same session; on a quieter
moment the new code gave 8.9-9.5, 12.0-12.6, 9.9-10.4 and 12.9-13.8 us, and the previous full
`make bench` had the old code at 13.4, 18.0, 11.1 and 14.1 us.

Issue 26 (one DSMC law for one run and for the batch): the DSMC step's per-joint float
arithmetic went; `DsmcLaw.step` is one row of `DsmcLaw.control`, written in numpy on arrays of
runs, which the batch calls on all its runs (same bits for the single run: 5 closed-loop
paper 001 variants compared, max difference 0). Measured in one process, old and new law
objects interleaved, 20 x 200 steps, medians: dlsmc 10.0 -> 17.1 us (x1.72), dtsmc 12.4 ->
21.8 us (x1.76), under a load average of ~12 on the 2 cores. That is 0.9-1.1 % of a 2 ms
period against a ~360 us DDS round trip, so the <= 15 us target of these two rows is given up
for one law instead of two kept equal by tests.

The 7-joint arms have a figure of their own (next section).

Where a DTSMC step's time goes now (medians of single calls on the same states):
{parts['step']:.1f} us in all, of which `inertia_and_bias` {parts['dyn']:.1f} us (Pinocchio's crba,
nonLinearEffects and computeGeneralizedGravity {parts['pin']:.1f} us of it: C^ and G^ have
different factors, so G is needed apart), the reference {parts['ref']:.1f} us, the numpy side of the step (the power over 2n values, the
delta_D and D^ products, the saturation check, the four output arrays) {parts['numpy']:.1f} us;
the rest, ~{parts['step'] - parts['dyn'] - parts['ref'] - parts['numpy']:.1f} us, is the law's other
numpy calls on n-vectors and the call itself. Profile
of 4004 DTSMC steps (cProfile, tottime; cProfile inflates the Python-level share):

```
{prof}
```
"""
    return Result(rows, details)


# 7-joint arms of example-robot-data: (name, model spec, controller joints, q(0), target)
SEVEN_JOINT_ARMS = (
    ('Panda', 'panda', None, None, None),  # config/panda_tvsl.yaml: fingers locked (JointView)
    ('xArm7', 'example-robot-data/xarm_description/urdf/xarm7.urdf', [],
     [0.0] * 7, [0.3, 0.3, 0.3, 0.5, 0.3, 0.5, 0.3]),
)
ARM_TARGET = (20.0, 40.0)  # [us] median, p99 of a 7-joint law step (issue 13)
# The DSMC laws on an arm: paper 001's gains (config/paper001_*.yaml) on every joint, delta_D = I,
# tracking q_d(t) = q(0) + 0.2 sin(t) rad per joint (paper 001 prints no reference; this one
# starts where the arm rests and stays inside both arms' URDF position limits over the 2 s).
# From the TVSL's set-point instead (0.3-0.5 rad away), DTSMC saturates the Panda's 12 N m
# wrist joints on every step and diverges: not a step worth timing.
_DSMC_ARM = {'dsmc.lambda': [3.0], 'dsmc.h': [2.0], 'dsmc.delta_a': [5.0], 'dsmc.delta_d': [],
             'dsmc.p': 0.6, 'reference.type': 'sinusoid', 'reference.amplitude': [0.2],
             'reference.frequency': [1.0], 'reference.phase': [0.0]}


def arm_case(spec, joints, q0, target, law: str):
    """(controller parameters, q(0) of the whole arm) of `law` on one of `SEVEN_JOINT_ARMS`."""
    if spec == 'panda':
        sc = load_scenario('panda')
        ctl = dict(sc.controller)
        q0 = np.array(sc.plant['initial_positions'], dtype=float)
    else:
        ctl = {'model': spec, 'joints': joints, 'target_positions': target,
               'tvsl.v_max': [], 'tvsl.a_max': [1.5], 'tvsl.c_f': [2.0], 'sample_time': T}
        q0 = np.array(q0, dtype=float)
    values = {**ctl, 'law': law}
    if law in ('dlsmc', 'dtsmc'):
        n = len(ctl['target_positions'])
        values.update(_DSMC_ARM, **{'reference.offset': q0[:n].tolist(),
                                    'target_positions': []})
    return values, q0


def _arm_run(values, q0):
    """(model, view or None, states of a 2 s closed loop of the law against the arm)."""
    from tvsl_control.core.dynamics.joint_view import JointView
    from tvsl_control.core.sim.loop import simulate
    model = controller_model(values)
    view = model if isinstance(model, JointView) else None
    n = model.n
    if view is not None:  # the plant: the arm with the fingers rigidly where they start
        view.lock(q0[n:])
    lw = build_law(values, model=model, q_start=q0[:n])
    r = simulate(model.base, lw, sample_time=T, duration=2.0, q0=q0[:n], substeps=1)
    return model, view, r


def _arm_samples(values, q0, model, view, r, passes: int) -> np.ndarray:
    """Per-call wall times [s] of the step as smc_controller calls it (lock check first)."""
    n = model.n
    locked = q0[n:]
    out = []
    for _ in range(passes):
        lw = build_law(values, model=model, q_start=q0[:n])
        lw.start(0.0, r.q[0], r.dq[0])
        it = iter(range(len(r.t)))

        def one():
            k = next(it)
            if view is not None:
                view.lock(locked)  # what smc_controller does per state
            lw.step(r.t[k], r.q[k], r.dq[k])
        out.append(time_calls(one, samples=len(r.t), warmup=0))
    return np.concatenate(out)


def _floor_samples(model, law: str, r, passes: int) -> np.ndarray:
    """Per-call wall times [s] of the Pinocchio calls alone that the law's step makes
    (crba, nonLinearEffects; computeCoriolisMatrix for law (5)) on the same states."""
    import pinocchio as pin
    pm = model.base.pin_model
    data = pm.createData()
    coriolis = law == 'tvsl'
    out = []
    for _ in range(passes):
        it = iter(range(len(r.t)))

        def one():
            k = next(it)
            q, dq = r.q[k], r.dq[k]
            pin.crba(pm, data, q)
            pin.nonLinearEffects(pm, data, q, dq)
            if coriolis:
                pin.computeCoriolisMatrix(pm, data, q, dq)
        out.append(time_calls(one, samples=len(r.t), warmup=0))
    return np.concatenate(out)


def _busy(k: int) -> float:
    x = 0.0
    for _ in range(k):
        x += 1.5
    return x


def fixed_work_samples(median_us: float, samples: int) -> np.ndarray:
    """Per-call wall times [s] of a call of fixed work -- a loop of Python float additions, no
    numpy, no Pinocchio: a footprint of a few cache lines -- sized to a median of `median_us`:
    what this machine does to the tail of a call that long and that small. Sized in three rounds
    of 301 calls (the loop's cost per turn is measured, not assumed)."""
    k = 200
    for _ in range(3):
        med = float(np.median(time_calls(lambda: _busy(k), samples=301, warmup=10))) * 1e6
        k = max(1, round(k * median_us / med))
    return time_calls(lambda: _busy(k), samples=samples, warmup=0)


def _one_state_samples(values, q0, model, view, r, passes: int) -> np.ndarray:
    """Per-call wall times [s] of the step on one state of run r again and again (t moving on by
    T, q and dq those of the run's middle sample): the same state every call, so a slow call
    there is not a particular state (the law's own memory -- its observer's samples, its lines'
    rotation -- still moves)."""
    n = model.n
    locked = q0[n:]
    k = len(r.t) // 2
    q, dq = r.q[k], r.dq[k]
    out = []
    for _ in range(passes):
        lw = build_law(values, model=model, q_start=q0[:n])
        lw.start(0.0, q, dq)
        it = iter(range(len(r.t)))

        def one():
            i = next(it)
            if view is not None:
                view.lock(locked)
            lw.step(i * T, q, dq)
        out.append(time_calls(one, samples=len(r.t), warmup=0))
    return np.concatenate(out)


def _arm_parts(values, q0, model, view, r) -> dict:
    """Medians [us] of single calls on run r's states: tvsl_discrete's step and its parts."""
    import pinocchio as pin
    lw = build_law(values, model=model, q_start=q0[:model.n])
    lw.start(0.0, r.q[0], r.dq[0])
    pm, data = model.base.pin_model, model.base.create_data()
    ks = range(100, len(r.t))
    D, h = lw._dynamics(r.q[0], r.dq[0])
    locked = q0[model.n:]

    def med(fn):
        it = iter(ks)
        return float(np.median(time_calls(lambda: fn(next(it)), samples=len(ks),
                                          warmup=0))) * 1e6
    obs = lw.observer
    return {
        'step': med(lambda k: lw.step(r.t[k], r.q[k], r.dq[k])),
        'lock': med(lambda k: view.lock(locked)) if view is not None else 0.0,
        'dyn': med(lambda k: lw._dynamics(r.q[k], r.dq[k])),
        'pin': med(lambda k: (pin.crba(pm, data, r.q[k]),
                              pin.nonLinearEffects(pm, data, r.q[k], r.dq[k]))),
        'observer': med(lambda k: obs.update(float(k) * T, r.dq[k], D, h, h)),
        'saturate': med(lambda k: lw.saturate(r.u[k])),
        'slope': med(lambda k: lw.slope(float(r.t[k]))),
    }


# Medians of the 7-joint steps, this code / the code before issue 13's change, measured in ONE
# process: the old tree imported as a second package, the two laws stepped alternately state
# by state on the same states (so the machine's load hits both alike); see the section text.
# Where the time went before and after (medians [us] of single calls, old -> new, interleaved
# call by call in one process on the Panda's tvsl_discrete states; load average ~10 on 2 cores,
# so absolute values are inflated ~4x against a quiet run: compare them with each other only).
BEFORE_PARTS = {'step': (84.1, 68.5), 'lock check': (8.1, 3.8), 'inertia_and_bias': (17.7, 18.2),
                'saturation': (7.5, 5.5), 'observer update': (19.9, 18.8)}
BEFORE_ARMS = {  # (arm, law): new / old median ratio
    ('Panda', 'dlsmc'): 0.90,
    ('Panda', 'dtsmc'): 0.90,
    ('Panda', 'tvsl'): 0.92,
    ('Panda', 'tvsl_discrete'): 0.74,
    ('xArm7', 'dlsmc'): 1.01,
    ('xArm7', 'dtsmc'): 0.96,
    ('xArm7', 'tvsl'): 0.99,
    ('xArm7', 'tvsl_discrete'): 0.83,
}


@figure('law_step_arms', title='Controller compute per step, 7-joint URDF arms, each law',
        order=11)
def law_step_arms(ctx) -> Result:
    passes = 2 if ctx.quick else 6
    rows, parts, prof, tails = [], None, '', []
    for label, spec, joints, q0_, target in SEVEN_JOINT_ARMS:
        for law in LAWS:
            values, q0 = arm_case(spec, joints, q0_, target, law)
            model, view, r = _arm_run(values, q0)
            ours = _arm_samples(values, q0, model, view, r, passes)
            base = _floor_samples(model, law, r, passes)
            med, p99 = median_p99(ours * 1e6)
            bmed, bp99 = median_p99(base * 1e6)
            per_pass = ours.reshape(passes, -1)
            slow_in = (per_pass > np.percentile(ours, 99)).sum(axis=0)
            tails.append((label, law, int((slow_in >= max(2, (passes + 1) // 2)).sum()), med, p99,
                          *median_p99(_one_state_samples(values, q0, model, view, r, passes)
                                      * 1e6),
                          *median_p99(fixed_work_samples(med, len(ours)) * 1e6)))
            what = (f'{law}, {label} 7 of 9 joints (fingers locked)' if view is not None
                    else f'{law}, {label} (7 joints)')
            floor = 'its Pinocchio calls alone (crba, nonLinearEffects' + (
                ', computeCoriolisMatrix)' if law == 'tvsl' else ')')
            rows.append(Row('law step, 7 joints', what, med, p99, 'us', floor, bmed, bp99,
                            f'<= {ARM_TARGET[0]:g} us median, p99 <= {ARM_TARGET[1]:g} us',
                            med <= ARM_TARGET[0] and p99 <= ARM_TARGET[1], samples=len(ours)))
            if label == 'Panda' and law == 'tvsl_discrete':
                parts = _arm_parts(values, q0, model, view, r)
                lw = build_law(values, model=model, q_start=q0[:model.n])
                lw.start(0.0, r.q[0], r.dq[0])
                locked = q0[model.n:]

                def steps(lw=lw, r=r, view=view, locked=locked):
                    for _ in range(4):
                        for k in range(len(r.t)):
                            view.lock(locked)
                            lw.step(r.t[k], r.q[k], r.dq[k])
                prof = profile_text(steps, top=12)
    p = parts
    tail_rows = '\n'.join(f'| {arm} | {law} | {m:.1f} / {q:.1f} us | {rep} | {om:.1f} / {oq:.1f} us '
                          f'| {fm:.1f} / {fq:.1f} us |'
                          for arm, law, rep, m, q, om, oq, fm, fq in tails)
    one_vs_run = [oq / q for _, _, _, _, q, _, oq, _, _ in tails]
    loop_vs_run = [fq / q for _, _, _, _, q, _, _, _, fq in tails]
    repeats = [rep for _, _, rep, *_ in tails]
    ratios = ', '.join(f'{arm} {law} {x:.2f}' for (arm, law), x in BEFORE_ARMS.items())
    parts_before = ', '.join(f'{k} {a:.1f} -> {b:.1f} us' for k, (a, b) in BEFORE_PARTS.items())
    details = f"""
Method: `law.step(t, q, dq)` of a law built by `build_law` on example-robot-data's Panda as
`config/panda_tvsl.yaml` runs it (7 arm joints through `JointView`, the two fingers locked: the
per-state `lock` check is timed with the step, as smc_controller calls it) and on xArm7 (7
joints, the plain nominal model), timed call by call with `perf_counter_ns` over the 1001
states of a 2 s closed loop of the same law against the same arm (fingers rigid, no model
error), {passes} passes. The TVSL laws drive the arm from q(0) to its set-point (Panda: the
scenario's; xArm7: {SEVEN_JOINT_ARMS[1][4]} from 0, a_max = 1.5 rad/s^2, c_f = 2 1/s, v_max and
effort limits from the URDF); the DSMC laws use paper 001's gains on every joint (lambda = 3,
h = 2, delta_A = 5, delta_D = I, p = 0.6) and track q(0) + 0.2 sin(t) rad. Baseline: the
Pinocchio calls the step makes, alone, on the same states (the floor no Python law goes below).

What was changed (numbers the same bit for bit: 311 arrays of 33 closed-loop runs -- papers
000 and 001 with sub-steps, delays, effort limits, boundary layers, model scales, filtered
observers, the SCARA under the TVSL laws, and all four laws on both 7-joint arms -- and of
every law on 300 random states per arm, NaN, +-0 and zero velocities included, compared
before and after with `tobytes`): the discrete TVSL's per-joint arithmetic (s and the
steering acceleration, ~18 numpy calls) on Python floats in numpy's order of operations; the
lumped-error observer's window kept newest-first in one preallocated block (each sample
written twice, at p and p + m) so the taps multiply a view instead of an array built from m
rows each step; `JointView.lock`'s per-state check on floats (it iterated numpy scalars);
the effort limit's check on floats first (most steps are within the limits, where the clip's
three numpy calls return u's own values); DTSMC's 2n magnitudes for the odd roots as one
`np.abs` (fabs, as `abs` of a float) instead of 2n `abs` calls and appends, and the roots'
signs without `math.copysign` where the sign is plain (x > 0 or x < 0; the call kept for +-0
and NaN). At
n = 7 a numpy call on a 7-vector still costs ~10 times one float operation, so the float
loops that served n = 3 stay the faster path there; no per-n second path was needed. Medians
new / old, the two packages' laws stepped alternately state by state in one process on the
same states (load average 10-15 on 2 cores: only ratios mean anything there): {ratios}.

The p99 column and this machine. Where the tail comes from, measured right after each row
(medians / p99 of single calls): how many states are among the slowest 1 % of calls in half
the passes or more (two at least; of {len(r.t)} states); the step on one state again and
again (t moving on by T, `_one_state_samples`); and a loop of Python float additions sized to
the step's median (no numpy, no Pinocchio: a footprint of a few cache lines,
`fixed_work_samples`):

| arm | law | step, the run's states | states among the slowest 1 % in half the passes or more | the step on one state | float loop, same median |
|---|---|---|---|---|---|
{tail_rows}

In this run: {min(repeats)}-{max(repeats)} states of {len(r.t)} were among the slowest in half
the passes; the one-state step's p99 was {min(one_vs_run):.2f}-{max(one_vs_run):.2f} times the
step's on the run's states (median {float(np.median(one_vs_run)):.2f}); the float loop's
{min(loop_vs_run):.2f}-{max(loop_vs_run):.2f} times (median
{float(np.median(loop_vs_run)):.2f}). Few repeating states and a one-state ratio near 1 say
that the tail is not in the states; a float-loop ratio below 1 says that the machine's
interruptions cost a call of the same length less when it touches a few cache lines than when
it goes through numpy and Pinocchio.

Before and after, the parts of the Panda's tvsl_discrete step (old -> new, medians of single
calls interleaved in one process under a load average of ~10: {parts_before}).

Where a tvsl_discrete step's time goes now (Panda, medians of single calls, this run):
{p['step']:.1f} us in all, of which the lock check {p['lock']:.1f} us, `inertia_and_bias`
{p['dyn']:.1f} us (Pinocchio's crba and nonLinearEffects {p['pin']:.1f} us of it), the observer's
update {p['observer']:.1f} us, the saturation {p['saturate']:.1f} us, the slope
{p['slope']:.1f} us (twice). Profile of 4004 Panda tvsl_discrete steps (cProfile, tottime;
cProfile inflates the Python-level share):

```
{prof}
```
"""
    return Result(rows, details)

# Medians [us] of the law step before the per-joint float arithmetic, measured with this
# figure's method on the same machine, in runs alternating with the after runs.
BEFORE_LAW_STEP = {'dlsmc': 14.7, 'dtsmc': 20.6, 'tvsl': 12.8, 'tvsl_discrete': 16.1}


def _dtsmc_parts(law, r) -> dict:
    """Medians [us] of single calls: the DTSMC step and what it is made of, on run r's states."""
    import pinocchio as pin
    model, data = law.model, law.data
    pm = model.base.pin_model
    ks = range(100, len(r.t))
    out = {}

    def med(fn):
        it = iter(ks)

        def one():
            fn(next(it))
        return float(np.median(time_calls(one, samples=len(ks), warmup=0))) * 1e6
    out['step'] = med(lambda k: law.step(r.t[k], r.q[k], r.dq[k]))
    out['dyn'] = med(lambda k: model.inertia_and_bias(r.q[k], r.dq[k], data))
    out['pin'] = (med(lambda k: pin.crba(pm, data, r.q[k]))
                  + med(lambda k: pin.nonLinearEffects(pm, data, r.q[k], r.dq[k]))
                  + med(lambda k: pin.computeGeneralizedGravity(pm, data, r.q[k])))
    out['ref'] = med(lambda k: law.reference(float(r.t[k])))
    # the numpy side of the step, as the step calls it (3-vectors, the 2n-vector of the roots)
    lst, lst2, vec = r.q[0].tolist(), np.abs(r.q[0]).tolist() * 2, r.q[0]
    D = model.inertia(r.q[0], data)
    dd, p = law.delta_d, law.p
    out['numpy'] = med(lambda k: ((np.array(lst2) ** p).tolist(), dd.dot(np.array(lst)).tolist(),
                                  vec + D.dot(np.array(lst)), law.saturate(vec),
                                  np.array(lst), np.array(lst), np.array(lst), np.array(lst)))
    return out
