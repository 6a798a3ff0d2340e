"""The docs' generated sections: every number they print comes from the code here.

    python -m tools.readme_tables           # print every section
    python -m tools.readme_tables --write   # rewrite them in place, where they stand
    python -m tools.readme_tables --check   # exit 1 naming the sections that drifted

A section is the text between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in one of the
docs (`doc_files`: README.md and docs/*.md);
`SECTIONS` maps each NAME to the function that writes it (the parameter reference of
`param_reference` among them). A section's prose lives in tools/templates/NAME.md, with
``{field}`` placeholders (`str.format`'s syntax) that the section's function fills, via `render`,
with values it has formatted, the wording that depends on a result among them; tables are
built here. test/test_readme.py holds the README to this output, so after a
change of a law or a default one ``--write`` refreshes every table and sentence, and the test
then keeps them. The runs are paper 000's example and paper 001's section 5 in-process
(`reproduce`), the fixed-line study's paper example (`studies.fixed_line`) and the sampling
study on the part of its grid that its figures depend on (`SAMPLING_BRACKETS`).
"""
from __future__ import annotations

import argparse
import functools
import math
import re
import string
import sys
from pathlib import Path

import numpy as np

from tvsl_control.cli import param_reference, reproduce

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
TEMPLATES = Path(__file__).resolve().parent / 'templates'   # the sections' prose


def doc_files() -> list:
    """The docs a user reads: README.md, then docs/*.md."""
    return [README, *sorted((ROOT / 'docs').glob('*.md'))]


def docs_text() -> str:
    """Every doc's text, one after the other (what the tests hold to the code)."""
    return '\n'.join(p.read_text() for p in doc_files())
MODEL_ERRORS = {'model_scale.inertia': 0.95, 'model_scale.coriolis': 0.8,
                'model_scale.gravity': 0.9}    # paper 001's D^, C^, G^ (the README's sentence)


# ---------------------------------------------------------------------- the runs, once each
def paper000(law: str, T: float = 0.002, **scale) -> tuple:
    """`reproduce.paper000_rows` (per joint), cached: several sections print from one run.

    The cache is keyed on (law, T, scale) as values: lru_cache alone keys ``paper000('tvsl')``
    and ``paper000('tvsl', 0.002)`` apart and ran the same 6 s simulation twice."""
    return _paper000(law, float(T), tuple(sorted(scale.items())))


@functools.lru_cache(maxsize=None)
def _paper000(law: str, T: float, scale: tuple) -> tuple:
    scale = dict(scale)
    if not scale:
        return tuple(reproduce.paper000_rows(law, T))
    from tvsl_control.core.design import tvsl_lines
    from tvsl_control.core.sim.scenario import load_scenario
    sc = load_scenario('paper000').with_overrides(controller={'law': law, **scale})
    r = sc.simulate(duration=reproduce.HORIZON)
    m, c = r.metrics(), sc.controller
    lines = tvsl_lines.design_lines(r.q[0] - r.q_d[0], c['tvsl.v_max'], c['tvsl.a_max'], c['tvsl.c_f'])
    return tuple({'itae_ratio': float(m.itae[i] / tvsl_lines.itae(d.A, d.e0, d.c_f,
                                                         horizon=reproduce.HORIZON))}
                 for i, d in enumerate(lines))


@functools.lru_cache(maxsize=None)
def paper001() -> tuple:
    return tuple(reproduce.paper001_rows())


@functools.lru_cache(maxsize=None)
def fixed_line_example() -> dict:
    """The fixed-line study at paper 000's e(0) (scale 1), each law once."""
    from tvsl_control.studies import fixed_line
    return {law: fixed_line.run_one(law) for law in fixed_line.LAWS}


#: The sampling study's coarse T grid (24 points, `sampling.t_grid`) cut to the points its
#: README figures depend on: paper 001's 2, 4 and 40 ms, the brackets of the eq. (34) and
#: measured-band crossings (9.2-16.3 ms) and of the first loss (61.7-109 ms, then refined as
#: the full study refines). On the full grid (`tvsl_study sampling`, 2 min here) the same
#: figures come out: held 68.6 / 79.6 ms, lost 70.1 / 81.3 ms, T_max 14.57 / 10.99 ms,
#: max|s| = 0.1 at 15.65 / 9.33 ms (DLSMC / DTSMC). `sampling_findings` refuses a result whose
#: crossings or loss fall on the ends of these brackets (the cut would then hide a point).
SAMPLING_BRACKETS = ((0.009, 0.017), (0.06, 0.11))


@functools.lru_cache(maxsize=None)
def sampling_study() -> dict:
    from tvsl_control.studies import sampling
    grid = [T for T in sampling.t_grid(sampling.DEFAULT_SAMPLES)
            if any(abs(T - p) < 1e-12 for p in sampling.PAPER_T)
            or any(lo <= T <= hi for lo, hi in SAMPLING_BRACKETS)]
    return sampling.run(grid=grid, workers=2)


#: The discrete TVSL's delay x inertia-error envelope (studies/delay.py target_tasks): paper
#: 000's example, and the URDF arm (delay.URDF_ARM) for the discrete TVSL and law (5).
def delay_targets_tasks(arm: str | None = None) -> list[dict]:
    """run_one's keyword sets of a delay-targets table, one per row in the table's order."""
    from tvsl_control.studies import delay
    tasks = delay.target_tasks(arm)
    if arm is not None:
        # law (5) in the tight band; without the inertia estimate two periods late, where the
        # fixed-gain loop misses, with d(t) and without (what the arm's d(t) costs there)
        tasks += delay.target_tasks(arm, law='tvsl', kappas=(0.8, 1.0, 1.25), jitter=False)
        tasks += [dict(law='tvsl_discrete', delay=2, kappa=k, arm=arm, disturbance=dist,
                       gains='fixed') for dist in (True, False) for k in (0.5, 0.8)]
    return tasks


@functools.lru_cache(maxsize=None)
def delay_targets_runs(arm: str | None = None) -> tuple:
    from tvsl_control.studies import delay
    from tvsl_control.studies.runner import run_many
    return tuple(run_many(delay.run_one, delay_targets_tasks(arm), workers=2))


# ---------------------------------------------------------------------- the sections
def _span(values, fmt: str) -> str:
    """'lo-hi' of `values` formatted with `fmt`, one number if both print the same."""
    lo, hi = format(float(np.min(values)), fmt), format(float(np.max(values)), fmt)
    return lo if lo == hi else f'{lo}-{hi}'


def render(name: str, **values: str) -> str:
    """Section `name`'s prose: `TEMPLATES`/<name>.md with its ``{field}``s filled from `values`
    (`str.format_map`), each already formatted; the file's last newline is not the section's.

    The template holds the fixed words, the code the numbers and the wording that depends on
    them. KeyError unless the template's fields are exactly the keys of `values`."""
    text = (TEMPLATES / f'{name}.md').read_text()
    fields = {f for _, f, _, _ in string.Formatter().parse(text) if f is not None}
    if fields != values.keys():
        raise KeyError(f'template {name}.md: fields {sorted(fields)}, values {sorted(values)}')
    return text.format_map(values).removesuffix('\n')


def _pct(x: float, digits: int = 2) -> str:
    return f'{100.0 * x:.{digits}g}'


def reproduce_paper000() -> str:
    rows = paper000('tvsl') + paper000('tvsl_discrete')
    return '```\n' + reproduce.format_paper000(list(rows)) + '\n```'


def paper000_findings() -> str:
    """The paragraph on law (5) as printed against the discrete law, its numbers from the runs."""
    j2 = [paper000('tvsl', T)[1] for T in (0.002, 0.0005, 0.0001)]
    disc = paper000('tvsl_discrete')
    errs = paper000('tvsl_discrete', **MODEL_ERRORS)
    a_peak = max(r['acceleration_ratio'] for r in disc)
    signed = lambda r, key: f'{100 * (r[key] - 1):+.1f}'
    return render(
        'paper000-findings', j2_itae=_pct(j2[0]['itae_ratio'] - 1, 1),
        j2_acceleration=_pct(j2[0]['acceleration_ratio'] - 1),
        j2_rise_mrad=f"{j2[0]['largest_rise'] * 1e3:.0f}",
        j2_itae_05=signed(j2[1], 'itae_ratio'), j2_itae_01=signed(j2[2], 'itae_ratio'),
        j2_acceleration_05=signed(j2[1], 'acceleration_ratio'),
        j2_acceleration_01=signed(j2[2], 'acceleration_ratio'),
        itae_dev=_pct(max(abs(r['itae_ratio'] - 1) for r in disc)),
        de_bound='<=' if all(r['velocity_ratio'] <= 1 for r in disc) else 'above',
        dde_bound='a_max' if a_peak <= 1 else
        f'{a_peak:.4f} a_max (its first 20 ms: d(t) is not learnt yet)',
        rise=f"{max(r['largest_rise'] for r in disc):.1e}",
        itae_dev_model_errors=_pct(max(abs(r['itae_ratio'] - 1) for r in errs)))


def reproduce_paper001() -> str:
    return '```\n' + reproduce.format_paper001(list(paper001())) + '\n```'


def paper001_findings() -> str:
    rows = paper001()
    at = {(r['law'], r['T']): r for r in rows}
    lo, dl, dt = 0.002, at['dlsmc', 0.002], at['dtsmc', 0.002]
    better = np.array(dl['rms_error_late']) / np.array(dt['rms_error_late'])
    band = [s / b for r in rows for s, b in zip(r['max_abs_s_late'], r['band_eq17'])]
    growth = {law: _span(np.array(at[law, 0.04]['rms_error_late']) /
                         np.array(at[law, 0.004]['rms_error_late']), '.0f')
              for law in ('dlsmc', 'dtsmc')}
    return render(
        'paper001-findings', better=_span(better, '.0f'),
        dtsmc_rms=f"{dt['rms_error_late'][0]:.1e}", dlsmc_rms=f"{dl['rms_error_late'][0]:.1e}",
        T_ms=f'{lo * 1e3:g}', dtsmc_torque_kNm=f"{dt['max_abs_torque'][0] / 1e3:.1f}",
        dlsmc_torque_Nm=f"{dl['max_abs_torque'][0]:.0f}", band=_span(band, '.1f'),
        dlsmc_growth=growth['dlsmc'], dtsmc_growth=growth['dtsmc'])


def fixed_line_findings() -> str:
    runs = fixed_line_example()
    ref = runs['tvsl_discrete']['itae']
    worse = 100.0 * (runs['fixed_constant_rate']['itae'] / ref - 1)
    sat = 100.0 * (1 - runs['fixed_saturated']['itae'] / ref)
    return render(
        'fixed-line-findings', itae_better=' % / '.join(f'{x:.1f}' for x in worse),
        time_off_line=' s / '.join(f'{x:.2f}'
                                   for x in runs['fixed_constant_rate']['time_off_line']),
        saturated_better=_span(sat, '.0f'))


def sampling_findings() -> str:
    res = sampling_study()
    f = res['findings']
    (c_lo, c_hi), (l_lo, l_hi) = SAMPLING_BRACKETS
    for law, x in f.items():
        inside = [c_lo < x['t_max_eq34'] < c_hi, c_lo < x['t_measured_band_req'] < c_hi,
                  x['T_held'] is not None and l_lo < x['T_held'],
                  x['T_lost'] is not None and x['T_lost'] < l_hi]
        if not all(inside):
            raise ValueError(f'sampling {law}: a finding at the end of the cut grid '
                             f'{SAMPLING_BRACKETS}: widen SAMPLING_BRACKETS')
    band = [v for x in f.values() for p in x['at_paper_T'].values() for v in p['s_over_band17']]
    held = all(not np.any(np.asarray(p['rho']) >= 1) for x in f.values()
               for p in x['at_paper_T'].values())
    ms = lambda v, fmt='.0f': format(1e3 * v, fmt)
    dl, dt = f['dlsmc'], f['dtsmc']
    tau = min(min(x['euler_viscous_limit_per_joint']) for x in f.values())
    return render(
        'sampling-findings', band=_span([round(b, 2) for b in band], '.2g'),
        which='neither' if held else 'a', dlsmc_lost_ms=ms(dl['T_lost']),
        dtsmc_lost_ms=ms(dt['T_lost']), tau_ms=ms(tau),
        band_req=f"{res['settings']['band_req']:g}",
        dlsmc_t_max_ms=ms(dl['t_max_eq34'], '.1f'), dtsmc_t_max_ms=ms(dt['t_max_eq34'], '.1f'),
        dlsmc_band_req_ms=ms(dl['t_measured_band_req'], '.1f'),
        dtsmc_band_req_ms=ms(dt['t_measured_band_req'], '.1f'))


DELAY_TARGETS_HEAD = ('| d [periods] | D^/D | ITAE vs eq. (12) [%] | max \\|de\\| / v_max | '
                      'max \\|dde\\| / a_max | largest rise of \\|e\\| [rad] | target |',
                      '|---|---|---|---|---|---|---|')


def delay_target_label(r: dict, tag_gains: bool = True) -> tuple[str, str]:
    """The first two cells of a delay-targets row (the delay with its tags, D^/D) of a run or of
    its task (`delay_targets_tasks`)."""
    jitter = r.get('jitter', 0.0)
    d = f"{r['delay']}" + (f" +- 1 on {jitter:.0%} of the steps" if jitter else '')
    tags = ([] if r['law'] == 'tvsl_discrete' else ['law (5)']) + \
        (['no inertia estimate'] if tag_gains and r.get('gains') == 'fixed' else []) + \
        ([] if r.get('disturbance', True) else ['no d(t)'])
    if tags:
        d = f"{d} ({', '.join(tags)})"
    return d, f"{r['kappa']:g}"


def delay_target_line(r: dict, worst: bool = False, tag_gains: bool = True) -> str:
    """One row of a delay-targets table: the figures per joint ('a / b'), or with `worst` the
    worst joint's and its number ('+0.76 (6)'); law (5) rows, runs without d(t) and (with
    `tag_gains`) runs without the inertia estimate say so."""
    from tvsl_control.studies import delay
    d, k = delay_target_label(r, tag_gains)
    name, target = delay.target_of(r)
    if r['diverged']:
        return f'| {d} | {k} | diverged | | | | {name}: MISSED |'
    verdict = 'met' if delay.meets(r, target) else 'MISSED'

    def cells(values, fmt, signed=False):
        v = np.asarray(values, float)
        if not worst:
            return ' / '.join(format(x, fmt) for x in v)
        j = int(np.argmax(np.abs(v) if signed else v))
        return format(v[j], fmt) if v[j] == 0 else f'{format(v[j], fmt)} ({j + 1})'
    itae = cells(100 * (np.asarray(r['itae_ratio']) - 1), '+.2f', signed=True)
    return (f"| {d} | {k} | {itae} | {cells(r['velocity_ratio'], '.3f')} | "
            f"{cells(r['acceleration_ratio'], '.3f')} | {cells(r['largest_rise'], '.1e')} | "
            f"{name}: {verdict} |")


def delay_targets() -> str:
    """The discrete TVSL under command delay d (declared = real) and D^/D: paper 000, T = 2 ms."""
    return '\n'.join(DELAY_TARGETS_HEAD + tuple(delay_target_line(r)
                                                 for r in delay_targets_runs()))


@functools.lru_cache(maxsize=None)
def fixed_gain_runs() -> tuple:
    """Paper 000's envelope without the inertia estimate (`delay.FIXED_GAINS`)."""
    from tvsl_control.studies import delay
    from tvsl_control.studies.runner import run_many
    tasks = [dict(t, gains='fixed') for t in delay.target_tasks()]
    return tuple(run_many(delay.run_one, tasks, workers=2))


def delay_targets_fixed() -> str:
    """The same table as `delay_targets`, the controller without its inertia estimate."""
    return '\n'.join(DELAY_TARGETS_HEAD + tuple(delay_target_line(r, tag_gains=False)
                                                 for r in fixed_gain_runs()))


DELAY_TARGETS_URDF_HEAD = (DELAY_TARGETS_HEAD[0].replace('[%]', '[%] (worst joint)')
                           .replace('a_max |', 'a_max (worst joint) |'), DELAY_TARGETS_HEAD[1])


def delay_targets_urdf() -> str:
    """The same envelope on the URDF arm (7 joints): the worst joint of each run."""
    from tvsl_control.studies import delay
    return '\n'.join(DELAY_TARGETS_URDF_HEAD + tuple(delay_target_line(r, worst=True)
                                   for r in delay_targets_runs(delay.URDF_ARM)))


TIMING_HEAD = ('| timing trace | T [ms] | stale steps [%] | longest stale run | lag median / max '
               '[periods] | ITAE vs eq. (12) [%] | max \\|u\\| / regular loop\'s | \\|e\\| end / '
               '\\|e(0)\\| | target |',
               '|---|---|---|---|---|---|---|---|---|')


def timing_line(task: dict, row: dict, reference: dict) -> str:
    """One row of the delay-timing table (studies/delay.py `timing_tasks`)."""
    from tvsl_control.core.sim.timing_trace import TimingTrace
    from tvsl_control.studies import delay
    T = row['sample_time']
    N = int(round(delay.DURATION['paper000'] / T)) + 1
    trace = delay.timing_of(task['trace'], N, T).fit(N)
    s = trace.summary()
    assert isinstance(trace, TimingTrace)
    name = (f"recorded {task['trace']}" if isinstance(task['trace'], str) else trace.name) + \
        (' (no inertia estimate)' if row.get('gains') == 'fixed' else '')
    tname, bound = delay.timing_target_of(task, row)
    head = (f"| {name} | {T * 1e3:g} | {100 * s['stale_share']:.1f} | {s['longest_stale_run']} | "
            f"{s['lag_median']:g} / {s['lag_max']} |")
    if row['diverged']:
        return f'{head} diverged | | | {tname}: MISSED |'
    ok = delay.meets_timing(row, reference, bound)
    itae = ' / '.join(f'{100 * (x - 1):+.2f}' for x in row['itae_ratio'])
    torque = ' / '.join(f'{x:.2f}' for x in row['max_abs_torque'] / reference['max_abs_torque'])
    final = ' / '.join(f'{x:.1e}' for x in row['final_error_ratio'])
    target = tname if math.isinf(bound) else f'{tname} ({100 * bound:g} %)'
    return f"{head} {itae} | {torque} | {final} | {target}: {'met' if ok else 'MISSED'} |"


def timing_rows() -> list[tuple[dict, dict, dict]]:
    """(task, row, reference) of every timing row, in `timing_tasks` order."""
    from tvsl_control.studies import delay
    from tvsl_control.studies.runner import run_many
    tasks = delay.timing_tasks()
    rows = run_many(delay.run_one, tasks, workers=2)
    refs = {T: delay.timing_reference(T) for T in sorted({t['sample_time'] for t in tasks})}
    return [(t, r, refs[t['sample_time']]) for t, r in zip(tasks, rows)]


def delay_timing() -> str:
    """The discrete TVSL under the timing faults of a loaded host, recorded and synthetic."""
    return '\n'.join(TIMING_HEAD + tuple(timing_line(*x) for x in timing_rows()))


@functools.lru_cache(maxsize=None)
def dsmc_prediction_runs() -> dict:
    from tvsl_control.studies import delay
    from tvsl_control.studies.runner import run_many
    tasks = [dict(law=law, delay=d, kappa=1.0, declared=dec) for law in ('dlsmc', 'dtsmc')
             for d, dec in ((0, 0), (1, 0), (1, 1), (2, 0), (2, 2))]
    return {(r['law'], r['delay'], r['declared']): r
            for r in run_many(delay.run_one, tasks, workers=2)}


def delay_findings() -> str:
    """Paper 001's laws one and two periods late, without and with the prediction."""
    runs = dsmc_prediction_runs()

    def rms(law, d, dec):
        r = runs[(law, d, dec)]
        return 'diverged' if r['diverged'] else \
            '[' + ', '.join(f'{x:.1e}' for x in r['rms_error_steady']) + ']'
    rows = ['| law | d = 0 | d = 1, not declared | d = 1, predicted | d = 2, not declared | '
            'd = 2, predicted |', '|---|---|---|---|---|---|']
    for law in ('dlsmc', 'dtsmc'):
        rows.append(f"| {law} | {rms(law, 0, 0)} | {rms(law, 1, 0)} | {rms(law, 1, 1)} | "
                    f"{rms(law, 2, 0)} | {rms(law, 2, 2)} |")
    return render('delay-findings', table='\n'.join(rows))


#: Sections whose numbers depend on the host's floating-point kernels, with the relative margin
#: they are held to (every other section: to its last printed digit). DTSMC one and two periods
#: late chatters at kN m, so its rms error carries the rounding of the BLAS products and of
#: np.power, whose kernels differ between hosts: an AVX2 and an AVX-512 host of this kind gave
#: 8.9 / 8.7e-05, 6.0 / 6.2e-05, 5.1 / 5.0e-05, 2.7 / 2.8e-04 (2-4 %, printed to 2 digits).
#: DTSMC's rows of the section-5 table likewise: a relative 1e-16 .. 2e-15 added to every step's
#: q (one or a few ulps, alternating in sign: what another host's rounding does) moved joint 3's
#: rms error at T = 4 ms between 6.64e-05 and 7.78e-05 (7.26e-05 printed, -8.5 / +7.2 %), its
#: max|s| 3.88 -> 3.91e-02; DLSMC's rows, law (5)'s and every envelope table did not move a
#: printed digit under the same test. The text around the numbers, and every 'diverged', must
#: still be equal.
#: paper001-findings quotes those DTSMC runs, so its DTSMC figures carry the table's margin.
HOST_SENSITIVE = {'delay-findings': 0.10, 'reproduce-paper001': 0.15, 'paper001-findings': 0.15}
#: Of these sections, only the lines that start so carry the margin; the others are held to the
#: last digit.
HOST_SENSITIVE_LINES = {'reproduce-paper001': 'dtsmc '}
#: Of these (templated) sections, only these fields carry the margin: the figures computed from
#: DTSMC's runs (the factor DLSMC / DTSMC, DTSMC's rms error and torque, the band's span over
#: both laws, DTSMC's growth); the DLSMC figures and the words are held to the last digit.
HOST_SENSITIVE_FIELDS = {'paper001-findings': ('better', 'dtsmc_rms', 'dtsmc_torque_kNm', 'band',
                                               'dtsmc_growth')}

_NUMBER = re.compile(r'[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?')


def _within(printed: str, computed: str, margin: float) -> bool:
    """The same text with every number within `margin` (relative)."""
    if _NUMBER.split(printed) != _NUMBER.split(computed):
        return False
    a = [float(x) for x in _NUMBER.findall(printed)]
    b = [float(x) for x in _NUMBER.findall(computed)]
    return len(a) == len(b) and all(abs(x - y) <= margin * max(abs(x), abs(y))
                                    for x, y in zip(a, b))


def template_fields(name: str, text: str) -> dict | None:
    """{field: its text} of section `name`'s `text` read back through its template (None when
    the text is not the template's words around some values)."""
    parts = string.Formatter().parse((TEMPLATES / f'{name}.md').read_text().removesuffix('\n'))
    pattern = ''.join(re.escape(lit) + ('' if field is None else f'(?P<{field}>.+?)')
                      for lit, field, _, _ in parts)
    m = re.fullmatch(pattern, text, re.S)
    return None if m is None else m.groupdict()


def same_section(name: str, printed: str | None, computed: str) -> bool:
    """Whether the README's body of section `name` is what the code computed: equal, or for a
    `HOST_SENSITIVE` section the same text with every number (of its `HOST_SENSITIVE_LINES`
    lines, or its `HOST_SENSITIVE_FIELDS`, if it names some) within its margin."""
    if printed is None:
        return False
    if printed == computed:
        return True
    margin = HOST_SENSITIVE.get(name)
    if margin is None:
        return False
    fields = HOST_SENSITIVE_FIELDS.get(name)
    if fields is not None:
        a, b = template_fields(name, printed), template_fields(name, computed)
        return a is not None and b is not None and all(
            _within(a[k], b[k], margin) if k in fields else a[k] == b[k] for k in b)
    prefix = HOST_SENSITIVE_LINES.get(name)
    if prefix is None:
        return _within(printed, computed, margin)
    a, b = printed.split('\n'), computed.split('\n')
    return len(a) == len(b) and all(
        _within(x, y, margin) if x.startswith(prefix) and y.startswith(prefix) else x == y
        for x, y in zip(a, b))


#: Sections whose full run is too long for the unit suite (3 min on a loaded machine): a test
#: elsewhere recomputes a subset of their rows and compares them with the README's.
HELD_ELSEWHERE = {'delay-targets-urdf': 'test_xarm7_envelope.py (every row recomputed)',
                  'delay-timing': 'test_timing_faults.py (each row recomputed by its test)'}

SECTIONS = {
    'param-reference': param_reference.reference,
    'reproduce-paper000': reproduce_paper000,
    'paper000-findings': paper000_findings,
    'reproduce-paper001': reproduce_paper001,
    'paper001-findings': paper001_findings,
    'sampling-findings': sampling_findings,
    'fixed-line-findings': fixed_line_findings,
    'delay-targets': delay_targets,
    'delay-targets-urdf': delay_targets_urdf,
    'delay-targets-fixed': delay_targets_fixed,
    'delay-findings': delay_findings,
    'delay-timing': delay_timing,
}


# ---------------------------------------------------------------------- README in and out
def section(text: str, name: str) -> str | None:
    """The body of section `name` in `text` (without the marker lines), None if absent."""
    m = re.search(rf'<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->', text, re.S)
    return m.group(1) if m else None


def splice(text: str, name: str, body: str) -> str:
    """`text` with section `name`'s body replaced by `body`; ValueError if it has no markers."""
    if section(text, name) is None:
        raise ValueError(f'the text lacks the markers of section {name!r}')
    return re.sub(rf'(<!-- {name}:begin -->\n).*?(\n<!-- {name}:end -->)',
                  lambda m: m.group(1) + body + m.group(2), text, count=1, flags=re.S)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='readme_tables', description=__doc__.split('\n')[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument('--write', action='store_true',
                      help='rewrite the sections in the docs that hold them')
    mode.add_argument('--check', action='store_true', help='exit 1 if a section drifted')
    ap.add_argument('--docs', type=Path, nargs='+', default=None,
                    help='the files to look in (default: README.md and docs/*.md)')
    args = ap.parse_args(argv)
    bodies = {name: make() for name, make in SECTIONS.items()}
    if not (args.write or args.check):
        for name, body in bodies.items():
            print(f'<!-- {name}:begin -->\n{body}\n<!-- {name}:end -->\n')
        return 0
    texts = {p: p.read_text() for p in (args.docs or doc_files())}
    where = {n: next((p for p, text in texts.items() if section(text, n) is not None), None)
             for n in bodies}
    if args.check:
        stale = [n for n, b in bodies.items()
                 if where[n] is None or not same_section(n, section(texts[where[n]], n), b)]
        for n in stale:
            print(f'{where[n] or "docs"}: section {n} '
                  f'{"differs from the code" if where[n] else "has no markers"}', file=sys.stderr)
        return 1 if stale else 0
    missing = [n for n, p in where.items() if p is None]
    if missing:
        raise ValueError(f'no doc holds the markers of section(s) {missing}')
    for name, body in bodies.items():
        texts[where[name]] = splice(texts[where[name]], name, body)
    for p, text in texts.items():
        p.write_text(text)
    print(f'{len(bodies)} sections written into {len({*where.values()})} files')
    return 0


if __name__ == '__main__':
    sys.exit(main())
