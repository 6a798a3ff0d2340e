"""Figures of the in-process core: law step, one closed-loop run, the Monte Carlo batch."""
from __future__ import annotations

import numpy as np

from ..core.batch import batch_from_scenario, monte_carlo_inputs
from ..core.closed_form import closed_form_arm
from ..core.params import build_law, build_plant, controller_model
from ..core.scenario import load_scenario
from .harness import Result, Row, figure, median_p99, profile_text, time_calls, time_runs

SCENARIO = 'paper001_dlsmc'
T = 0.002
LAWS = ('dlsmc', 'dtsmc', 'tvsl', 'tvsl_discrete')
# TVSL drives a set-point: the SCARA from paper 001's q(0) to this target, gamma = 1 N m
_TVSL = {'reference.type': 'setpoint', 'target_positions': [1.0, 0.5, 0.2], 'tvsl.gamma': [1.0]}


class ClosedFormNominal:
    """The controller's model with D, C, G from the closed-form numpy model
    (core/closed_form.py) instead of Pinocchio, scaled like NominalModel: the baseline of the
    law-step figure (the laws only call these methods)."""

    def __init__(self, nominal):
        base = nominal.base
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
    details = f"""
Method: `law.step(t, q, dq)` of a law built by `build_law` from `config/{SCENARIO}.yaml`
(paper 001's model errors D^ = 0.95 D, C^ = 0.8 C, G^ = 0.9 G, F^ = 0.95 F; the TVSL laws drive
the SCARA to the set-point {_TVSL['target_positions']} with gamma = 1 N m), timed call by call
with `perf_counter_ns` over the 1001 states of a 2 s closed-loop run of the same law, {passes}
passes. Baseline: the same law object with a controller model whose D, C, G come from
`core/closed_form.py` (numpy) instead of Pinocchio.

What was changed (same numbers bit for bit; 11 closed-loop scenario variants compared before
and after): one fused Pinocchio call for D^ and C^ dq + G^ + F^ (`inertia_and_bias`), the TVSL
slope constant after t_f instead of two `np.where`, `np.any(boundary)` and `np.clip` decided
or replaced once per law, the sinusoid's constant products taken once, `ndarray.dot` instead
of `@`, one signed-power call for both DTSMC roots, the output built without the frozen
dataclass's per-field `__setattr__`. Before (same machine, same method): dlsmc 19.2, dtsmc
26.3, tvsl 17.7, tvsl_discrete 19.8 us median.

What stands in the way of DTSMC <= 15 us: a step is ~55 numpy calls on 3-vectors at ~0.2 us
each (~0.35 us with a Python float operand) plus three Pinocchio calls (~1.1 us); the terminal
law needs ~12 calls more than DLSMC (two odd roots, the shaping term). Going lower means
leaving numpy for the per-joint arithmetic (a compiled kernel, or scalar code per joint),
which would no longer give the same bits as the batch and node code paths. Profile of 4004
DTSMC steps (cProfile, tottime):

```
{prof}
```
"""
    return Result(rows, details)


def _sim_once(sc, substeps):
    return sc.simulate(10.0, substeps=substeps)


@figure('closed_loop', title='In-process closed-loop simulation, one SCARA run, T = 2 ms',
        order=20)
def closed_loop(ctx) -> Result:
    repeat = 3 if ctx.quick else 7
    sc = load_scenario(SCENARIO)
    rows = []
    walls = {}
    for sub in (1, 4):
        w = time_runs(lambda: _sim_once(sc, sub), repeat)
        walls[sub] = w
        rt = 10.0 / w
        rows.append(Row('closed loop', f'{SCENARIO}, 10 s, RK4 substeps = {sub}'
                        + (' (arm_sim default)' if sub == 4 else ''),
                        float(np.median(rt)), float(np.percentile(rt, 1)), 'x', '-', None, None,
                        '>= 50x real time', float(np.median(rt)) >= 50.0, samples=repeat))
    r1, r4 = _sim_once(sc, 1), _sim_once(sc, 4)
    late = r1.t >= 3.0
    rms1 = np.sqrt(np.mean((r1.q - r1.q_d)[late] ** 2, axis=0))
    rms4 = np.sqrt(np.mean((r4.q - r4.q_d)[late] ** 2, axis=0))
    dq_max = float(np.max(np.abs(r1.q - r4.q)))
    e1, e2 = _energy_drift(1), _energy_drift(2)
    events = _count_events(sc, r1)
    prof = profile_text(lambda: _sim_once(sc, 1), top=10)
    per_step = float(np.median(walls[1])) / 5000 * 1e6
    details = f"""
Method: `load_scenario('{SCENARIO}').simulate(10 s)` (5001 samples: law step, record, plant
step), {repeat} runs each; the figure is simulated time / wall time (p99 column: the slowest
1 % of runs, i.e. the 1st percentile of the factor). No baseline is asked for.

Accuracy of one RK4 sub-step per 2 ms period: against 4 sub-steps the trajectories differ by
at most {dq_max:.1e} rad ({dq_max / rms4.max():.1%} of the rms tracking error), and the rms
tracking error after 3 s is {np.array2string(rms1, precision=6)} vs
{np.array2string(rms4, precision=6)} (rad, rad, m), a relative difference of at most
{np.max(np.abs(rms1 - rms4) / rms4):.1e}: the integration error is far below what the loop
is run for. The energy check of test_integrate.py (the SCARA swinging freely
for 5 s, joint 3 held by a constant force, no friction) gives a relative energy drift of
{e1:.1e} with 1 sub-step of 2 ms and {e2:.1e} with 2 of 1 ms (the default). So substeps = 1
is accurate enough for this loop; arm_sim's default stays 4.

What was changed for speed (same numbers bit for bit): the law step (previous figure), and in
the plant step the RK4 multipliers as cached arrays (a float * array product costs 0.34 us, an
array * array one 0.21 us, ten per RK4), a branch-free stage torque, the disturbance evaluated
without its call layers, and cheaper mode and crossing tests. Before: 0.58 s per run at 4
sub-steps (17x), 0.244 s at 1 (41x).

What stands in the way of 50x at 4 sub-steps, and keeps 1 sub-step near the line: {per_step:.0f} us
per period at 1 sub-step is ~14 us of law, ~18 us of RK4 (4 ABA calls, 24 vector operations,
three disturbance evaluations), ~4 us on average for the friction events ({events} mode
changes in 10 s, each located to 1e-12 s by ~9 extra RK4 evaluations) and ~3 us of
recording. All of it is numpy's per-call overhead on 3-vectors; the cure for many runs is the
batch simulator below (~2 us per run and period). Profile of one run (cProfile, tottime):

```
{prof}
```
"""
    return Result(rows, details)


def _energy_drift(substeps: int) -> float:
    """Relative drift of K + V - u.q over 5 s of the frictionless SCARA (test_integrate.py)."""
    from ..core import integrate
    from ..core.model import Friction, load_model
    model = load_model('scara_3dof')
    model = model.with_friction(Friction.none(model.n))
    arm = closed_form_arm('scara_3dof')
    data = model.create_data()
    u = np.array([0.0, 0.0, -0.5 * 9.8])
    q, dq = np.array([0.1, 0.5, 0.0]), np.array([2.0, -3.0, 0.5])
    energy = lambda q, dq: arm.kinetic_energy(q, dq) + arm.potential_energy(q) - u @ q
    E0, worst = energy(q, dq), 0.0
    for k in range(2500):
        q, dq = integrate.step(model, data, q, dq, u, k * T, T, None, substeps)
        worst = max(worst, abs(energy(q, dq) - E0))
    return worst / abs(E0)


def _count_events(sc, r) -> int:
    """Friction mode changes the plant integrator locates along a recorded run."""
    from ..core.integrate import Integrator
    setup = build_plant(sc.plant)
    integ = Integrator(setup.model)
    n = 0
    for k in range(len(r.t) - 1):
        integ.step(r.q[k], r.dq[k], r.u[k], r.t[k], T, setup.disturbance, 1)
        n += len(integ.last_events)
    return n


def _single_mc(sc, mc, i, substeps):
    a, b, c, f = mc['scale'][i]
    s = sc.with_overrides(
        plant={'friction.viscous': mc['viscous'][i].tolist(),
               'friction.coulomb': mc['coulomb'][i].tolist(),
               'disturbance.amplitude': mc['amplitude'][i].tolist(),
               'disturbance.frequency': mc['frequency'][i].tolist(),
               'disturbance.phase': mc['phase'][i].tolist()},
        controller={'model_scale.inertia': a, 'model_scale.coriolis': b,
                    'model_scale.gravity': c, 'model_scale.friction': f})
    return s.simulate(10.0, substeps=substeps)


@figure('batch', title='Batch: 1000 in-process runs of 10 s at T = 2 ms (Monte Carlo)', order=30)
def batch(ctx) -> Result:
    runs = 1000
    repeat = 1 if ctx.quick else 3
    base_runs = 4 if ctx.quick else 10
    rows, notes = [], []
    for name, reps in (('paper001_dlsmc', repeat), ('paper001_dtsmc', 1)):
        sc = load_scenario(name)
        mc = monte_carlo_inputs(runs, seed=1)
        last = {}

        def go():
            last['r'] = batch_from_scenario(sc, duration=10.0, substeps=1, record=(), **mc)
        w = time_runs(go, reps)
        single = time_runs(lambda it=iter(range(base_runs)): _single_mc(sc, mc, next(it), 1),
                           base_runs)
        med, p99 = median_p99(w)
        bmed, bp99 = median_p99(single * runs)
        law = name.split('_')[1]
        rows.append(Row('batch', f'{law}: {runs} runs x 10 s, substeps = 1', med, p99, 's',
                        f'single-run simulate in a loop ({base_runs} runs timed, x {runs})',
                        bmed, bp99, '<= 20 s', med <= 20.0, samples=reps))
        b = last['r']
        notes.append(f'{law}: {b.events} friction events located; rms tracking error after 3 s '
                     f'over the runs, median {np.array2string(np.median(b.rms_error, 0), precision=3)}'
                     f', worst {np.array2string(b.rms_error.max(0), precision=3)} (rad, rad, m)')
    details = f"""
Method: `core/batch.py` (`batch_from_scenario` with `monte_carlo_inputs(1000)`: per-run model
error factors, plant friction, disturbance amplitude, frequency and phase), the whole 10 s of
all 1000 runs stepped together over a leading batch axis; {repeat} repetitions for DLSMC, 1
for DTSMC. Baseline: `Scenario.simulate` of the same settings run by run, {base_runs} runs
timed and multiplied by 1000 (median and p99 of the per-run time): the full loop would take
minutes per repetition. test_batch.py holds every batch run to its single run (<= 2e-14 rad
DLSMC, 5e-11 rad DTSMC over 2 s, friction events included).

The design change: one numpy call serves all runs, D, C, G from the closed forms (batched),
an unpivoted elimination for q'' (D is SPD, structurally zero entries skipped), and the
hybrid stick/slip rule of the single-run integrator vectorised, the runs with a friction event
in a sub-step handled as a sub-batch (crossings located by a vectorised Illinois iteration).
substeps = 1 for both (see the closed-loop figure for its accuracy).

{chr(10).join('- ' + n for n in notes)}
"""
    return Result(rows, details)
