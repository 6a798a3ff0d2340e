"""Figures of the in-process simulation: one closed-loop run, the Monte Carlo batch; and the
in-place update of BENCHMARKS.md for these and the law-step figure (law_figures.py)."""
from __future__ import annotations

import numpy as np

from tvsl_control.core.sim.batch import batch_from_scenario, monte_carlo_inputs
from tvsl_control.core.dynamics.closed_form import closed_form_arm
from tvsl_control.core.params.tables import build_law, build_plant
from tvsl_control.core.sim.scenario import load_scenario
from .harness import Result, Row, figure, profile_text, time_calls, time_runs, median_p99
from .law_figures import BEFORE_LAW_STEP, BEFORE_ARMS, SCENARIO, T
from .step_error import describe as describe_step_error, step_error_study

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
    walls[2] = time_runs(lambda: _sim_once(sc, 2), 3)  # for the text: no row, no target
    sc_dt = load_scenario('paper001_dtsmc')    # reported beside it (issue 13): no target
    for sub in (1, 4):
        rt = 10.0 / time_runs(lambda: _sim_once(sc_dt, sub), repeat)
        rows.append(Row('closed loop', f'paper001_dtsmc, 10 s, RK4 substeps = {sub}',
                        float(np.median(rt)), float(np.percentile(rt, 1)), 'x',
                        target="- (reported; the target is DLSMC's)", samples=repeat))
    r1 = _sim_once(sc, 1)
    e1, e2, e4 = _energy_drift(1), _energy_drift(2), _energy_drift(4)
    st = _substep_study()
    se = {name: step_error_study(load_scenario(name), load_scenario(name).simulate(
        10.0, substeps=4), stride=5 if ctx.quick else 1)
        for name in ('paper001_dlsmc', 'paper001_dtsmc')}
    bd = _breakdown(sc, r1)
    prof = profile_text(lambda: _sim_once(sc, 1), top=10)
    per = {k: float(np.median(w)) / 5000 * 1e6 for k, w in walls.items()}
    b = BEFORE_CLOSED_LOOP
    p0, dt = st['paper000'], st['paper001_dtsmc']
    details = f"""
Method: `load_scenario('{SCENARIO}').simulate(10 s)` (5001 samples: law step, record, plant
step), {repeat} runs each; the figure is simulated time / wall time (p99 column: the slowest
1 % of runs, i.e. the 1st percentile of the factor). No baseline is asked for.

What was changed for speed, same numbers bit for bit (the 24 scenario variants of the law-step
figure, and 78 integrator runs -- Stribeck and partial or heavy dry friction, no viscous term,
stuck joints, callable and broadcast disturbances, 1, 2 and 4 sub-steps -- whose states and
friction events are identical before and after). First: RK4 multipliers as cached arrays, a
branch-free stage torque, the disturbance without its call layers, cheaper mode and crossing
tests (before that: 0.58 s per run at 4 sub-steps, 17x; 0.244 s at 1, 41x). Then, for this
target: the law step (previous figure); the smooth-mode RK4 step (dry-friction signs frozen,
eq. 49 friction, and the frictionless arm) with its vector arithmetic and stage torques on
Python floats per joint in `rk4`'s order, one loop per stage, only ABA's three arguments made
arrays (RK4 had 36 numpy operations on 3-vectors at ~0.25 us), the stepper built once per run
and kept; the disturbance per joint with `math.cos`, cached from one step to the next
((k + 1) T == k T + T for ~70 % of k); while a friction event is located, the RK4 step's first
stage kept (Illinois steps again and again from the same state); the zero-crossing test on
floats. Before these (same machine, this figure run three times on the old code alternating
with three runs on the new, load average about 1): {b[1]}x at 1 sub-step, {b[4]}x at 4 (medians),
against 51.0-56.2x and 23.2-23.4x in the same session (the previous full `make bench` had the
old code at 45.8x and 20.9x).

Where the time goes at 1 sub-step, {per[1]:.0f} us per period (median run). `simulate`'s
loop timed part by part ({bd['total']:.0f} us per period with the clocks), means per period: the law {bd['law']:.1f} us (`DsmcLaw.step`), the
recording of its nine outputs {bd['record']:.1f} us, the plant step {bd['plant']:.1f} us:
{bd['smooth']:.1f} us when no friction event happens, plus {bd['events']:.1f} us per period for the
{bd['event_steps']} steps with one ({bd['n_events']} mode changes in 10 s, each located to 1e-12 s by
Illinois iterations of one RK4 step each: an event step takes {bd['event_us']:.0f} us, ~{bd['event_us'] / bd['smooth']:.0f}
smooth steps). At 4 sub-steps ({per[4]:.0f} us per period) the plant's four RK4 steps alone take
~{bd['smooth4']:.0f} us: 50x (40 us per period) is out of reach there without compiled code (of a
smooth plant step's {bd['smooth']:.0f} us at 1 sub-step, its four ABA calls are {4 * bd['aba']:.1f} us; the
rest is Python and numpy around them), and at 1 sub-step {_margin(rows[0].median)}. For many runs the cure is the batch
simulator below (~2 us per run and period). Profile of one run at 1 sub-step (cProfile,
tottime; cProfile inflates the Python-level share):

```
{prof}
```

The default `substeps` (PLANT_PARAMS, arm_sim; `Scenario.simulate` falls back to the same 4)
stays 4. Against 16 sub-steps:

| run | sub-steps | median \\|q - q_16\\| after 3 s / rms error (worst joint) | rms error after 3 s, relative change (worst joint) | friction events |
|---|---|---|---|---|
{_study_rows(st)}

Paper 000's arm (no friction): the ITAE of law (5) and of the discrete TVSL at 1 sub-step is
within {p0['itae_1_4']:.0e} (relative) of 4 sub-steps; ITAE / eq. (12) is {p0['ratio_1']} (tvsl,
tvsl_discrete; joints 1, 2) at 1 sub-step and {p0['ratio_4']} at 4, and q differs by at most
{p0['dq_1_4']:.1e} rad between the two. The
energy check of test_integrate.py (the SCARA swinging freely for 5 s, no friction) drifts by
{e1:.1e} (relative) at 1 sub-step, {e2:.1e} at 2 and {e4:.1e} at 4. For paper 000 and DLSMC one
sub-step would do. DTSMC decides it: its torques reach kN m in the first steps and its
chattering drives a velocity reversal every few periods; at 1 sub-step the state differs from
the converged one by a median {dt[1]['dev']:.1%} of DTSMC's rms tracking error on the worst
joint (at 2: {dt[2]['dev']:.1%}, at 4: {dt[4]['dev']:.2%}), and the rms error itself moves by
{dt[1]['rms']:.1%} ({dt[4]['rms']:.1%} at 4): the integration error would no longer be negligible
against what paper 001's DTSMC figures measure. 2 sub-steps would keep DTSMC's rms error
within {dt[2]['rms']:.1%} (median deviation {dt[2]['dev']:.1%}) at half of arm_sim's plant cost, but
run at {10.0 / np.median(walls[2]):.0f}x here, short of the target too. A
change of the default must change `Scenario.simulate`'s fallback (a literal 4 in
core/sim/scenario.py) with it, or the lockstep == in-process comparison of test_nodes.py fails
(paper 000: {p0['dq_1_4']:.1e} rad between 1 and 4 sub-steps, against its 1e-9).
""" + describe_step_error(se)
    return Result(rows, details)


# Real-time factors of the closed loop before the per-joint float arithmetic (law and smooth
# RK4), measured with this figure's method on the same machine, alternating with the after runs.
BEFORE_CLOSED_LOOP = {1: 39.1, 4: 18.0}


def _margin(factor: float) -> str:
    m = factor / 50.0 - 1.0
    # the spread of this figure over five full runs of the final code on this machine, other
    # agents' work coming and going (load average 0.7-1.0)
    spread = 'five full runs of this figure on this code ranged from 50.5x to 56.2x'
    if m >= 0:
        return f'the margin is {m:.0%}, within the run-to-run spread ({spread})'
    return f'this run fell {-m:.0%} short ({spread}: the target sits inside the spread)'


def _substep_study() -> dict:
    """Accuracy of 1, 2 and 4 RK4 sub-steps: paper 000's ITAE, paper 001 against 16 sub-steps."""
    from tvsl_control.core.design import tvsl_lines
    out = {}
    sc0 = load_scenario('paper000')
    itae, dq_max, ratio = [], [], {1: [], 4: []}
    for law in ('tvsl', 'tvsl_discrete'):
        sc = sc0.with_overrides(controller={'law': law})
        r = {k: sc.simulate(6.0, substeps=k) for k in (1, 4)}
        e0 = r[4].q[0] - r[4].q_d[0]
        c_f = np.broadcast_to(np.asarray(sc.controller['tvsl.c_f'], dtype=float), e0.shape)
        cf = np.array([tvsl_lines.itae(d.A, d.e0, d.c_f, horizon=6.0)
                       for d in tvsl_lines.design_lines(e0, sc.controller['tvsl.v_max'][0],
                                                sc.controller['tvsl.a_max'][0], c_f)])
        m = {k: r[k].metrics().itae for k in r}
        itae.append(np.max(np.abs(m[1] / m[4] - 1)))
        dq_max.append(np.max(np.abs(r[1].q - r[4].q)))
        for k in (1, 4):
            ratio[k].append('[' + ', '.join(f'{x:.4f}' for x in m[k] / cf) + ']')
    out['paper000'] = {'itae_1_4': float(max(itae)), 'dq_1_4': float(max(dq_max)),
                       'ratio_1': ' and '.join(ratio[1]), 'ratio_4': ' and '.join(ratio[4])}
    for name in ('paper001_dlsmc', 'paper001_dtsmc'):
        sc = load_scenario(name)
        r = {k: sc.simulate(10.0, substeps=k) for k in (1, 2, 4, 16)}
        late = r[16].t >= 3.0
        rms = {k: np.sqrt(np.mean((x.q - x.q_d)[late] ** 2, axis=0)) for k, x in r.items()}
        res = {}
        for k in (1, 2, 4):
            dev = np.median(np.abs(r[k].q - r[16].q)[late], axis=0) / rms[16]
            res[k] = {'dev': float(dev.max()), 'rms': float(np.max(np.abs(rms[k] / rms[16] - 1))),
                      'events': _count_events(sc, r[k], k)}
        res[16] = {'events': _count_events(sc, r[16], 16)}
        out[name] = res
    return out


def _study_rows(st) -> str:
    lines = []
    for name in ('paper001_dlsmc', 'paper001_dtsmc'):
        for k in (1, 2, 4):
            x = st[name][k]
            lines.append(f"| {name} | {k} | {x['dev']:.1e} | {x['rms']:.1e} | {x['events']} |")
        lines.append(f"| {name} | 16 | - | - | {st[name][16]['events']} |")
    return '\n'.join(lines)


def _breakdown(sc, r) -> dict:
    """Per-period costs [us] at 1 sub-step: `sim.simulate`'s loop over run r's length with a
    clock around the law step, the recording and the plant step (events counted)."""
    import time
    import pinocchio as pin
    from tvsl_control.core.sim.integrate import Integrator
    setup = build_plant(sc.plant)
    law = build_law(sc.controller, q_start=setup.q0)
    n, N = setup.model.n, len(r.t)
    rec = [np.empty((N, n)) for _ in range(8)] + [np.zeros((N, n), dtype=bool)]
    integ = Integrator(setup.model)
    advance, data, dist = integ._advance, integ.data, setup.disturbance
    q, dq = np.array(setup.q0, dtype=float), np.array(setup.dq0, dtype=float)
    # the steps with a friction event, found beforehand (the timed loop passes no event list:
    # recording events costs a few us a step); its run is the same as r, bit for bit
    n_ev, event_steps = 0, set()
    for k in range(N - 1):
        integ.step(r.q[k], r.dq[k], r.u[k], r.t[k], T, dist, 1)
        if integ.last_events:
            n_ev += len(integ.last_events)
            event_steps.add(k)
    Q, DQ, U, S, C, G, QD, DQD, SAT = rec
    clock = time.perf_counter_ns
    law_ns = rec_ns = ev_ns = 0
    smooth = []
    law.start(0.0, q, dq)
    start = clock()
    for k in range(N):
        t = k * T
        c0 = clock()
        o = law.step(t, q, dq)
        c1 = clock()
        Q[k], DQ[k] = q, dq
        U[k], S[k], C[k], G[k] = o.u, o.s, o.c, o.gain
        QD[k], DQD[k], SAT[k] = o.q_d, o.dq_d, o.saturated
        c2 = clock()
        law_ns += c1 - c0
        rec_ns += c2 - c1
        if k + 1 < N:
            q, dq = advance(data, q, dq, o.u, t, T, dist, 1, None)
            d = clock() - c2
            if k in event_steps:
                ev_ns += d
            else:
                smooth.append(d)
    total = (clock() - start) / N * 1e-3
    smooth4 = []
    for k in range(0, N - 1, 10):
        c0 = clock()
        advance(data, rec[0][k], rec[1][k], rec[2][k], k * T, T, dist, 4, None)
        smooth4.append(clock() - c0)
    pm, tau = setup.model.pin_model, rec[2][1]
    it = iter(range(N))
    aba = np.median(time_calls(lambda: pin.aba(pm, data, rec[0][next(it)], rec[1][0], tau),
                               samples=N, warmup=0)) * 1e6
    steps, ev_steps = N - 1, len(event_steps)
    return {'total': total, 'law': law_ns / N * 1e-3, 'record': rec_ns / N * 1e-3, 'aba': float(aba),
            'smooth': float(np.mean(smooth)) * 1e-3, 'smooth4': float(np.median(smooth4)) * 1e-3,
            'events': ev_ns / steps * 1e-3, 'event_steps': ev_steps, 'n_events': n_ev,
            'event_us': ev_ns / max(ev_steps, 1) * 1e-3,
            'plant': (sum(smooth) + ev_ns) / steps * 1e-3}


def _energy_drift(substeps: int) -> float:
    """Relative drift of K + V - u.q over 5 s of the frictionless SCARA (test_integrate.py)."""
    from tvsl_control.core.sim import integrate
    from tvsl_control.core.dynamics.friction import Friction
    from tvsl_control.core.dynamics.load import load_model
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


def _count_events(sc, r, substeps: int = 1) -> int:
    """Friction mode changes the plant integrator locates along a recorded run."""
    from tvsl_control.core.sim.integrate import Integrator
    setup = build_plant(sc.plant)
    integ = Integrator(setup.model)
    n = 0
    for k in range(len(r.t) - 1):
        integ.step(r.q[k], r.dq[k], r.u[k], r.t[k], T, setup.disturbance, substeps)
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
Method: `core/sim/batch.py` (`batch_from_scenario` with `monte_carlo_inputs(1000)`: per-run model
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
substeps = 1 for both (see the closed-loop figure for its accuracy). The law is `DsmcLaw`
itself (`DsmcLaw.control` on arrays of runs; the batch's own copy of it, `_BatchDsmc`, went in
issue 26 for a few per cent: old / new interleaved in one process, 1000 runs x 4 s, CPU time
(the wall clock swung 3x under a load average of ~12), best of 2: DTSMC 5.07 / 5.35 s (x1.06),
DLSMC 5.64 / 6.35 s (x1.13; the old code's two runs 5.64 and 7.81 s)).
The batch keeps its own vectorised plant (core/sim/batch_plant.py) beside core/sim/plant.py: the
single-run plant stepped run by run is the baseline column (~20x slower).

{chr(10).join('- ' + n for n in notes)}
"""
    return Result(rows, details)


# ============================================================== BENCHMARKS.md, in place

# Rows of BENCHMARKS.md's "Changes made for speed" table for these figures, keyed by their
# "after" cell (cli/bench.py writes the table on a full `make bench`; `update` below rewrites
# these rows in place).
CHANGE_ROWS = {
    'law step rows': (
        '| law step: one fused Pinocchio call for D^ and C^ dq + G^ + F^; TVSL slope constant '
        'after t_f; no per-step `np.any` / `np.clip` / `np.where`; output built without the '
        "frozen dataclass's `__setattr__`; then the DSMC step's per-joint arithmetic, the "
        "sinusoid reference and the model's C^ dq + G^ + F^ on Python floats (numpy kept for "
        'the odd roots, the BLAS products and Pinocchio). Same numbers bit for bit (24 '
        'closed-loop scenario variants, random-state law and model checks). '
        '| core/control/law.py, dsmc.py, tvsl.py, model.py '
        '| dlsmc 19.2, dtsmc 26.3, tvsl 17.7, tvsl_discrete 19.8 us; before the float '
        'arithmetic: dlsmc {dlsmc}, dtsmc {dtsmc}, tvsl {tvsl}, tvsl_discrete {tvsl_discrete} us '
        '| law step rows |'),
    'closed loop rows': (
        '| plant step: RK4 multipliers as cached arrays, branch-free stage torque, disturbance '
        'without call layers, cheaper mode and crossing tests; the sim loop without per-step '
        'look-ups; then the smooth-mode RK4 step and the disturbance on Python floats per joint '
        "(one loop per stage, only ABA's arguments as arrays, the stepper kept), d(t) cached "
        'from step to step, the first RK4 stage kept while a friction event is located. Bit '
        'for bit (states and friction events). '
        '| core/sim/integrate.py, sim.py, dsmc.py '
        '| 0.58 s per 10 s run at 4 sub-steps (17x), 0.244 s at 1 (41x); before the float '
        'arithmetic: {sub1}x at 1, {sub4}x at 4 | closed loop rows |'),
    'law step, 7 joints rows': (
        "| 7-joint law step: the discrete TVSL's per-joint arithmetic on Python floats; the "
        "observer's window one preallocated newest-first block (no array built from its rows "
        "each step); `JointView.lock`'s and the effort limit's checks on floats; DTSMC's "
        'magnitudes as one `np.abs` and copysign only for +-0 and NaN. Bit for bit (33 '
        'closed-loop runs, random states on both arms, every law). '
        '| core/control/tvsl.py, observer.py, reduced.py, law.py, dsmc.py '
        '| medians new / old, interleaved in one process: {arms} | law step, 7 joints rows |'),
}


def change_values() -> dict:
    """The placeholders of `CHANGE_ROWS`: the before figures of these and the law figures."""
    arms = ', '.join(f'{arm} {law} {x:.2f}' for (arm, law), x in BEFORE_ARMS.items())
    return {**BEFORE_LAW_STEP, 'sub1': BEFORE_CLOSED_LOOP[1], 'sub4': BEFORE_CLOSED_LOOP[4],
            'arms': arms or '-'}

UPDATABLE = ('law_step', 'closed_loop')


def splice(text: str, rows: list, details: list, *, note: str) -> str:
    """BENCHMARKS.md with these figures' rows, sections and changes rows replaced where they
    stand; everything else as it was."""
    from .harness import table
    lines = text.splitlines()
    by_figure = {}
    for r in rows:
        by_figure.setdefault(r.figure, []).append(r)
    out, done = [], set()
    for ln in lines:
        cells = ln.split('|')
        fig = cells[1].strip() if ln.startswith('|') and len(cells) > 2 else None
        if fig in by_figure:
            if fig not in done:  # the figure's new rows where its first old row stood
                out += table(by_figure[fig]).splitlines()[2:]
                done.add(fig)
            continue
        after = cells[-2].strip() if ln.startswith('|') and len(cells) > 2 else None
        if after in CHANGE_ROWS:
            out.append(CHANGE_ROWS[after].format(**change_values()))
            continue
        out.append(ln)
    missing = set(by_figure) - done
    if missing:
        raise ValueError(f'no rows of {sorted(missing)} in the figures table to replace')
    sections = {f'## {fig.title}': res for fig, res in details}
    final, skip = [], False
    for ln in out:
        if ln.startswith('## '):
            skip = False
            if ln in sections:
                final += [ln, '', note, '', sections.pop(ln).details.strip(), '']
                skip = True
                continue
        if not skip:
            final.append(ln)
    if sections:
        raise ValueError(f'no sections {sorted(sections)} in BENCHMARKS.md to replace')
    return '\n'.join(final).rstrip('\n') + '\n'


def update(path, names, quick: bool) -> int:
    """Run these figures (the harness's way) and splice them into `path`."""
    from .harness import update_benchmarks
    return update_benchmarks(path, names, quick, splice=splice,
                             what='This section and its rows were',
                             command='benchmarks.core_figures update')


def _main(argv=None) -> int:
    import argparse
    from pathlib import Path
    ap = argparse.ArgumentParser(prog='core_figures')
    sub = ap.add_subparsers(dest='mode', required=True)
    u = sub.add_parser('update', help='run law_step and closed_loop, splice them into '
                       'BENCHMARKS.md in place')
    u.add_argument('--only', default=','.join(UPDATABLE),
                   help=f'comma-separated, of {", ".join(UPDATABLE)}')
    u.add_argument('--quick', action='store_true')
    u.add_argument('--output', default=str(Path(__file__).resolve().parents[1] / 'BENCHMARKS.md'))
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.only.split(',') if n.strip()]
    if not set(names) <= set(UPDATABLE):
        ap.error(f'--only: {sorted(set(names) - set(UPDATABLE))} cannot be updated here')
    return update(args.output, names, args.quick)


if __name__ == '__main__':
    import sys
    sys.exit(_main())
