"""Command delay and inertia error: where each law keeps its promises and where it stops working.

The loop as a ros2_control robot closes it: the answer to the state of t_k is held over
[t_k+d, t_k+d+1] (core/sim/loop.py ``command_delay``), and the controller declares the same d
(``command_delay``: it predicts the state its command meets, core/control/delay.py). The inertia
estimate is off by kappa = D^/D (``model_scale.inertia``). Per law:

- ``tvsl``, ``tvsl_discrete``: paper 000's example (6 s). ITAE over eq. (12) of the designed
  lines (integrated to the run's horizon), max |de| / v_max, max |dde| / a_max through 20 ms
  windows and the largest rise of |e|, both from 30 ms after the motion start (before that no law
  can know d(t) or the inertia);
- ``dlsmc``, ``dtsmc``: paper 001's SCARA scenarios (10 s, their own model errors D^ = 0.95 kappa
  D ...): the rms error after 3 s, and ITAE and peak acceleration over the same law's ideal run
  (d = 0, kappa = 1).

A run diverges when the state leaves the model's domain or turns non-finite. ``prediction``
rows repeat paper 001's laws at kappa = 1 without the prediction (the controller declares d = 0
while the plant delays), so what the prediction buys is measured. ``jitter`` rows: the real
delay one period longer or shorter than declared on 10 % of the steps, at random (seeded).
``timing`` rows (`timing_tasks`): the discrete TVSL under the timing faults of a loaded host
(core/sim/timing_trace.py), recorded and synthetic, at T = 1 and 2 ms.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.design import tvsl_lines
from ..core.sim.metrics import ACCELERATION_WINDOW, itae, largest_rise, windowed_acceleration
from ..core.params.tables import build_law, build_plant
from ..core.sim import timing_trace as tt
from ..core.sim.loop import simulate
from .common import STEADY_STATE_FROM, rms, scenario
from .runner import run_many, sample_seeds

NAME = 'delay'
FIGURES = ('delay.png',)
LAWS = ('tvsl', 'tvsl_discrete', 'dlsmc', 'dtsmc')
SCENARIO = {'tvsl': 'paper000', 'tvsl_discrete': 'paper000', 'dlsmc': 'paper001_dlsmc',
            'dtsmc': 'paper001_dtsmc'}
DURATION = {'paper000': 6.0, 'paper001_dlsmc': 10.0, 'paper001_dtsmc': 10.0,
            'xarm7': 3.0}  # [s]
#: the URDF arm the envelope is also measured on (config/xarm7_tvsl.yaml: 7 joints, d(t))
URDF_ARM = 'xarm7'
DELAYS = (0, 1, 2, 3)
KAPPAS = (0.4, 0.5, 0.65, 0.8, 1.0, 1.25, 1.6, 2.0, 2.5)
DEFAULT_SAMPLES = len(KAPPAS)
SETTLE = 0.03  # [s] peaks and rises are judged from here on (module docstring)
JITTER = 0.1   # share of steps whose real delay is one period off
SEED = 20261
#: the targets of the README's table (paper 000, tvsl_discrete)
TIGHT = {'kappa': (0.8, 1.25), 'itae': 0.02, 'velocity': 1.01, 'acceleration': 1.05,
         'rise': 1e-4}
WIDE = {'kappa': (0.5, 2.0), 'itae': 0.05, 'acceleration': 1.3}
#: The discrete TVSL without its online inertia estimate (which is on by the node's default):
#: the fixed-gain loop of core/design/stability.py with tvsl_discrete.py's AUTO_GAINS, kept as
#: the comparison (README, "Command delay": what the estimate buys).
FIXED_GAINS = {'tvsl.inertia_estimate': False}


def kappas(samples: int | None) -> np.ndarray:
    """The D^/D grid: KAPPAS, or `samples` values log-spaced over the same range with 1."""
    if samples is None or samples == len(KAPPAS):
        return np.array(KAPPAS)
    g = np.geomspace(KAPPAS[0], KAPPAS[-1], max(int(samples), 2))
    return np.unique(np.concatenate([np.round(g, 4), [1.0]]))


def delays_with_jitter(n_steps: int, delay: int, share: float, seed: int) -> np.ndarray:
    """Per-answer delays: `delay`, one period more or less on `share` of the steps (>= 0)."""
    rng = np.random.default_rng(int(seed))
    off = rng.random(n_steps) < share
    sign = np.where(rng.random(n_steps) < 0.5, -1, 1)
    return np.maximum(delay + np.where(off, sign, 0), 0)


def timing_of(spec, n_steps: int, sample_time: float):
    """A TimingTrace from a `TRACES` spec: a recorded trace's name, or (generator, kwargs) of
    core/sim/timing_trace.py ('stall' lengths given in seconds as ``seconds``)."""
    if isinstance(spec, tt.TimingTrace):
        return spec
    if isinstance(spec, str):
        return tt.load_trace(spec)
    kind, kw = spec
    kw = dict(kw)
    if 'seconds' in kw:
        kw['length'] = int(round(kw.pop('seconds') / sample_time))
    for key in ('at', 'every'):  # fractions of the run
        if isinstance(kw.get(key), float):
            kw[key] = int(kw[key] * n_steps)
    return getattr(tt, kind)(n_steps, **kw)


def run_one(law: str, delay: int, kappa: float, declared: int | None = None,
            jitter: float = 0.0, seed: int = 0, duration: float | None = None,
            arm: str | None = None, disturbance: bool = True, gains: str | None = None,
            sample_time: float | None = None, trace=None, timing=None) -> dict:
    """One closed loop; the figures of the module docstring (no series: small and picklable).

    `arm`: a scenario name (core/sim/scenario.py SCENARIOS) run instead of the law's own, e.g.
    `URDF_ARM` for a TVSL law (the row carries it as ``arm``); `disturbance` False: the
    scenario's d(t) switched off (what the disturbance costs, beside the same run with it);
    `gains` 'fixed': the controller runs `FIXED_GAINS` (no inertia estimate) instead of its
    defaults. `sample_time` [s]: T of both nodes (None: the scenario's). `trace` / `timing`: the
    plant follows a timing trace (a `timing_of` spec / a TimingTrace) instead of `delay`, which
    the controller still declares; the row then carries the trace's name and stale share.
    """
    name = SCENARIO[law] if arm is None else arm
    plant = {} if disturbance else {'disturbance.amplitude': [0.0]}
    if sample_time is not None:
        plant['sample_time'] = float(sample_time)
    base = scenario(name, plant=plant)
    dur = DURATION[name] if duration is None else float(duration)
    scale = float(base.controller.get('model_scale.inertia', 1.0)) * float(kappa)
    if gains not in (None, 'fixed'):
        raise ValueError(f"gains = {gains!r}: expected None or 'fixed'")
    sc = base.with_overrides(controller={'law': law, 'model_scale.inertia': scale,
                                         'command_delay': delay if declared is None
                                         else int(declared),
                                         **(FIXED_GAINS if gains else {})})
    setup = build_plant(sc.plant)
    T = setup.sample_time
    N = int(round(dur / T)) + 1
    plant_delay = delays_with_jitter(N, delay, jitter, seed) if jitter else delay
    spec = timing if timing is not None else trace
    traced = None if spec is None else timing_of(spec, N, T).fit(N)
    out = {'law': law, 'delay': int(delay), 'kappa': float(kappa),
           'declared': int(delay if declared is None else declared), 'jitter': float(jitter),
           'arm': name, 'disturbance': bool(disturbance), 'gains': gains, 'sample_time': T,
           'trace': None if traced is None else traced.name,
           'stale_share': None if traced is None else traced.stale_share()}
    try:
        law_obj = build_law(sc.controller, q_start=setup.q0)
        with np.errstate(all='ignore'):
            r = simulate(setup.model, law_obj, sample_time=T, duration=dur, q0=setup.q0,
                         dq0=setup.dq0, disturbance=setup.disturbance,
                         substeps=int(sc.plant.get('substeps', 4)),
                         effort_limits=setup.effort_limits, command_delay=plant_delay,
                         command_timing=traced)
        ok = bool(np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.dq)))
    except (ValueError, ArithmeticError, np.linalg.LinAlgError, RuntimeError):
        ok = False
    out['diverged'] = not ok
    if not ok:
        return out
    e, de = r.q - r.q_d, r.dq - r.dq_d
    late = r.t >= SETTLE - 1e-12
    ts, acc = windowed_acceleration(r.t, r.dq, ACCELERATION_WINDOW)
    out['itae'] = itae(r.t, e)
    out['max_abs_acceleration'] = np.max(np.abs(acc[ts >= SETTLE - 1e-12]), axis=0)
    out['max_abs_torque'] = np.max(np.abs(r.u), axis=0)
    if law.startswith('tvsl'):
        # the law's own limits: an empty tvsl.v_max is the URDF's (params.py)
        v_max, a_max = np.asarray(law_obj.v_max, float), np.asarray(law_obj.a_max, float)
        designs = law_obj.designs
        J = np.array([tvsl_lines.itae(x.A, x.e0, x.c_f, horizon=r.t[-1]) for x in designs])
        out['itae_ratio'] = out['itae'] / J
        out['velocity_ratio'] = np.max(np.abs(de), axis=0) / v_max
        out['acceleration_ratio'] = out['max_abs_acceleration'] / a_max
        out['largest_rise'] = largest_rise(e[late])
        out['final_error_ratio'] = np.abs(e[-1]) / np.maximum(np.abs(e[0]), 1e-12)
    else:
        steady = r.t >= STEADY_STATE_FROM - 1e-12
        out['rms_error_steady'] = rms(e[steady])
    return out


#: The envelope's grid (README delay-targets tables, bench delay_targets, test_delay): the
#: declared (= real) delays, D^/D, and the jittering rows (declared d, real d +- 1 on JITTER of
#: the steps; one seed per d, test_delay's).
TARGET_DELAYS = (0, 1, 2)
TARGET_KAPPAS = (0.5, 0.8, 1.0, 1.25, 2.0)
JITTER_KAPPAS = (0.8, 1.25)
JITTER_SEEDS = (11, 12, 13)
#: the jitter target: never diverges, ITAE within 5 % (no bound on the peaks)
JITTERED = {'itae': 0.05, 'acceleration': math.inf}


def target_tasks(arm: str | None = None, law: str = 'tvsl_discrete',
                 kappas=TARGET_KAPPAS, jitter: bool = True) -> list[dict]:
    """run_one's keyword sets for the envelope on `arm` (None: the law's own scenario)."""
    tasks = [dict(law=law, delay=d, kappa=float(k), arm=arm) for d in TARGET_DELAYS
             for k in kappas]
    if jitter:
        tasks += [dict(law=law, delay=d, kappa=k, jitter=JITTER, seed=JITTER_SEEDS[d], arm=arm)
                  for d in TARGET_DELAYS for k in JITTER_KAPPAS]
    return tasks


def target_of(row: dict) -> tuple[str, dict]:
    """The strictest target a run is held to: ('jitter', JITTERED), ('tight', TIGHT) inside
    TIGHT's D^/D band, else ('wide', WIDE)."""
    if row['jitter']:
        return 'jitter', JITTERED
    lo, hi = TIGHT['kappa']
    if lo - 1e-9 <= row['kappa'] <= hi + 1e-9:
        return 'tight', TIGHT
    return 'wide', WIDE


#: Timing faults of a loaded host (issue 24; core/sim/timing_trace.py), the controller declaring
#: d = 1 with its defaults, D^ = D: the traces recorded on a loaded host at their own T (1 ms),
#: and synthetic ones at T = 1 and 2 ms (`timing_of` specs; 'at' and 'every' as shares of the
#: run, a stall's length in seconds).
SYNTHETIC_TIMING = (
    ('stale_runs', {'delay': 1, 'runs': 3, 'length': (5, 50), 'seed': 1}),
    ('stale_runs', {'delay': 1, 'runs': 40, 'length': (5, 50), 'seed': 2}),
    ('jumping_delay', {'delays': (1, 2, 3, 4), 'seed': 3}),
    ('bursts', {'delay': 1, 'seed': 4}),
    ('stall', {'delay': 1, 'at': 0.1, 'seconds': 0.05}),
    ('stall', {'delay': 1, 'at': 1 / 12, 'seconds': 0.05, 'every': 1 / 6}),
    ('drops', {'delay': 1, 'share': 0.04, 'seed': 5}),
    ('drops', {'delay': 1, 'share': 0.5, 'seed': 6}))
TIMING_PERIODS = (1e-3, 2e-3)  # [s] of the synthetic rows
#: the targets: no divergence ever, torque within TORQUE x the regular loop's peak, |e| at
#: the end within FINAL of |e(0)|; ITAE within 10 % of eq. (12) under a recorded trace and
#: within 2 % where at most MILD_STALE of the steps are stale
TIMING_TARGETS = {'loaded': 0.10, 'mild': 0.02, 'degraded': math.inf}
MILD_STALE = 0.05
TORQUE = 2.0
FINAL = 0.01


def timing_tasks(fixed: bool = True) -> list[dict]:
    """run_one's keyword sets for the timing rows (`fixed`: the recorded traces again without
    the inertia estimate, what it buys there)."""
    tasks = [dict(law='tvsl_discrete', delay=1, kappa=1.0, sample_time=tt.load_trace(n).sample_time,
                  trace=n) for n in tt.recorded_traces()]
    if fixed:
        tasks += [dict(t, gains='fixed') for t in tasks]
    tasks += [dict(law='tvsl_discrete', delay=1, kappa=1.0, sample_time=T, trace=spec)
              for T in TIMING_PERIODS for spec in SYNTHETIC_TIMING]
    return tasks


def timing_reference(sample_time: float) -> dict:
    """The regular loop the timing rows are compared with (every answer held one period late)."""
    return run_one('tvsl_discrete', 1, 1.0, sample_time=sample_time)


def timing_target_of(task: dict, row: dict) -> tuple[str, float]:
    """('loaded', 0.10) for a recorded trace, ('mild', 0.02) for one at most MILD_STALE stale,
    else ('degraded', inf): the ITAE bound a timing row is held to."""
    if isinstance(task['trace'], str):
        return 'loaded', TIMING_TARGETS['loaded']
    if row['stale_share'] <= MILD_STALE + 1e-12:
        return 'mild', TIMING_TARGETS['mild']
    return 'degraded', TIMING_TARGETS['degraded']


def meets_timing(row: dict, reference: dict, itae_bound: float) -> bool:
    """No divergence, bounded torque, the arm at its target, the ITAE within `itae_bound`."""
    if row['diverged']:
        return False
    return bool(np.all(row['max_abs_torque'] <= TORQUE * reference['max_abs_torque'])
                and np.all(row['final_error_ratio'] <= FINAL)
                and np.all(np.abs(row['itae_ratio'] - 1.0) <= itae_bound))


def _tasks(ks) -> list[dict]:
    tasks = [dict(law=law, delay=d, kappa=float(k)) for law in LAWS for d in DELAYS for k in ks]
    # paper 001's laws without the prediction, and every law under a jittering delay
    tasks += [dict(law=law, delay=d, kappa=1.0, declared=0) for law in ('dlsmc', 'dtsmc')
              for d in (1, 2)]
    seeds = sample_seeds(SEED, 3)
    tasks += [dict(law='tvsl_discrete', delay=d, kappa=k, jitter=JITTER, seed=seeds[d])
              for d in (0, 1, 2) for k in (0.8, 1.0, 1.25)]
    return tasks + timing_tasks()


def meets(row: dict, target: dict) -> bool:
    """Does a tvsl run meet `target` (TIGHT or WIDE)?"""
    if row['diverged']:
        return False
    ok = np.all(np.abs(row['itae_ratio'] - 1.0) <= target['itae']) and \
        np.all(row['acceleration_ratio'] <= target['acceleration'])
    if 'velocity' in target:
        ok = ok and np.all(row['velocity_ratio'] <= target['velocity'])
    if 'rise' in target:
        ok = ok and np.all(row['largest_rise'] <= target['rise'])
    return bool(ok)


def _findings(runs: list[dict]) -> dict:
    f = {}
    main = [r for r in runs if not r['jitter'] and r['declared'] == r['delay']
            and r.get('trace') is None and r.get('gains') is None]
    for law in LAWS:
        mine = [r for r in main if r['law'] == law]
        per_delay = {}
        for d in DELAYS:
            rows = sorted((r for r in mine if r['delay'] == d), key=lambda r: r['kappa'])
            stable = [r['kappa'] for r in rows if not r['diverged']]
            entry = {'kappa_stable': [min(stable), max(stable)] if stable else None,
                     'diverged_at': [r['kappa'] for r in rows if r['diverged']]}
            if law.startswith('tvsl'):
                for tname, target in (('tight', TIGHT), ('wide', WIDE)):
                    lo, hi = target['kappa']
                    inside = [r for r in rows if lo - 1e-9 <= r['kappa'] <= hi + 1e-9]
                    entry[f'{tname}_met'] = all(meets(r, target) for r in inside)
                    good = [r for r in inside if not r['diverged']]
                    entry[f'{tname}_worst'] = {
                        'itae_percent': max((float(np.max(np.abs(r['itae_ratio'] - 1))) * 100
                                             for r in good), default=None),
                        'acceleration_ratio': max((float(np.max(r['acceleration_ratio']))
                                                   for r in good), default=None),
                        'velocity_ratio': max((float(np.max(r['velocity_ratio']))
                                               for r in good), default=None),
                        'largest_rise': max((float(np.max(r['largest_rise'])) for r in good),
                                            default=None),
                        'diverged': len(inside) - len(good)}
            else:
                one = next((r for r in rows if r['kappa'] == 1.0), None)
                entry['rms_error_steady_at_kappa_1'] = None if one is None or one['diverged'] \
                    else one['rms_error_steady']
            per_delay[str(d)] = entry
        f[law] = per_delay
    f['without_prediction'] = {
        law: {str(r['delay']): (None if r['diverged'] else r['rms_error_steady'])
              for r in runs if r['law'] == law and r['declared'] == 0 and r['delay'] > 0}
        for law in ('dlsmc', 'dtsmc')}
    f['timing'] = [{'trace': r['trace'], 'sample_time': r['sample_time'],
                    'stale_share': r['stale_share'], 'gains': r['gains'],
                    'diverged': r['diverged'],
                    'worst_itae_percent': None if r['diverged'] else
                    float(np.max(np.abs(r['itae_ratio'] - 1))) * 100}
                   for r in runs if r.get('trace') is not None]
    jit = [r for r in runs if r['jitter']]
    f['jitter'] = {'runs': len(jit), 'diverged': sum(r['diverged'] for r in jit),
                   'worst_itae_percent': max((float(np.max(np.abs(r['itae_ratio'] - 1))) * 100
                                              for r in jit if not r['diverged']), default=None)}
    return f


def run(samples: int | None = None, workers=None, scheduler=None) -> dict:
    """The map over (law, delay, D^/D) plus the prediction and jitter rows; the study result."""
    ks = kappas(samples)
    runs = run_many(run_one, _tasks(ks), workers=workers, scheduler=scheduler)
    rows = []
    for r in runs:
        n = len(r['itae']) if 'itae' in r else 0
        base = {k: r[k] for k in ('law', 'delay', 'declared', 'kappa', 'jitter', 'diverged',
                                  'sample_time', 'trace', 'stale_share', 'gains')}
        if not n:
            rows.append(dict(base))
            continue
        for j in range(n):
            row = dict(base, joint=j + 1)
            for k in ('itae', 'itae_ratio', 'velocity_ratio', 'acceleration_ratio',
                      'largest_rise', 'max_abs_acceleration', 'max_abs_torque',
                      'rms_error_steady'):
                if k in r:
                    row[k] = float(r[k][j])
            rows.append(row)
    return {'study': NAME,
            'settings': {'laws': list(LAWS), 'delays': list(DELAYS), 'kappas': ks.tolist(),
                         'scenarios': SCENARIO, 'durations': DURATION, 'settle': SETTLE,
                         'jitter': JITTER, 'seed': SEED, 'tight': TIGHT, 'wide': WIDE},
            'findings': _findings(runs), 'rows': rows, 'series': {'runs': runs}}


def plot(result: dict, out_dir):
    """delay.png: one heat map per law over (command_delay, D^/D) -- the worst joint's ITAE over
    eq. (12) (TVSL) or over the law's ideal run (DSMC), diverged runs crossed out."""
    from pathlib import Path

    from ..plots import plt, save_figure
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    st, runs = result['settings'], result['series']['runs']
    ks, ds = st['kappas'], st['delays']
    fig, axes = plt.subplots(1, len(st['laws']), figsize=(4.0 * len(st['laws']), 3.9),
                             squeeze=False)
    fig.suptitle('Command delay d (controller predicts d) x inertia estimate D^/D, T = 2 ms: '
                 'ITAE ratio of the worst joint (x: diverged)', fontsize=10)
    for ax, law in zip(axes[0], st['laws']):
        mine = {(r['delay'], r['kappa']): r for r in runs if r['law'] == law
                and not r['jitter'] and r['declared'] == r['delay']
                and r.get('trace') is None and r.get('gains') is None}
        ideal = mine.get((0, 1.0))
        grid = np.full((len(ds), len(ks)), np.nan)
        for i, d in enumerate(ds):
            for j, k in enumerate(ks):
                r = mine.get((d, k))
                if r is None or r['diverged']:
                    continue
                grid[i, j] = np.max(r['itae_ratio']) if 'itae_ratio' in r else \
                    np.max(np.asarray(r['itae']) / np.asarray(ideal['itae']))
        shown = np.log10(np.clip(grid, 1e-3, None))
        im = ax.imshow(shown, origin='lower', aspect='auto', cmap='viridis', vmin=0.0, vmax=1.0)
        for i, d in enumerate(ds):
            for j, k in enumerate(ks):
                v = grid[i, j]
                ax.text(j, i, 'x' if not np.isfinite(v) else f'{v:.3g}', ha='center',
                        va='center', fontsize=6.5, color='w' if np.isfinite(v) and v < 3 else 'k')
        ax.set_xticks(range(len(ks)), [f'{k:g}' for k in ks], fontsize=7)
        ax.set_yticks(range(len(ds)), [str(d) for d in ds])
        ax.set_xlabel('D^/D')
        ax.set_ylabel('command_delay [periods]')
        ax.set_title(f"{law} ({'vs eq. 12' if law.startswith('tvsl') else 'vs its d = 0, D^ = D run'})",
                     fontsize=9)
    fig.colorbar(im, ax=axes[0].tolist(), label='log10 ITAE ratio', shrink=0.85)
    return [save_figure(fig, out / 'delay.png')]
