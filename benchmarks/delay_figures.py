"""The delay targets of issue 10 as bench rows: met or missed, not timings.

The envelope (studies/delay.py: TIGHT, WIDE, JITTERED, `target_tasks`, `meets`) on paper 000's
example and on the URDF arm (delay.URDF_ARM, 7 joints), the discrete TVSL in-process with the
plant's command delay d = the declared one and the controller's inertia scaled by D^/D. One row
per arm, d and band; its figure is the worst joint's ITAE deviation from eq. (12) over the band's
runs, the target column holds the band's envelope, `met` says whether every run of the band
meets it. The full tables (every run, every figure) are the README's delay-targets sections,
made from the same runs by cli/readme_tables.py.
"""
from __future__ import annotations

import time

import numpy as np

from .harness import Result, Row, figure


def _envelope(name: str, target: dict) -> str:
    from tvsl_control.studies import delay
    if name == 'jitter':
        return (f"real d +- 1 on {delay.JITTER:.0%} of the steps, D^/D "
                f"{'/'.join(f'{k:g}' for k in delay.JITTER_KAPPAS)}: no divergence, ITAE within "
                f"{target['itae']:.0%}")
    lo, hi = target['kappa']
    text = f"D^/D in [{lo:g}, {hi:g}]: no divergence, ITAE within {target['itae']:.0%}"
    if 'velocity' in target:
        text += f", \\|de\\| <= {target['velocity']:g} v_max"
    text += f", \\|dde\\| <= {target['acceleration']:g} a_max"
    if 'rise' in target:
        text += f", \\|e\\| rising <= {target['rise']:g} rad"
    return text


def rows_of(runs: list, arm_label: str) -> list:
    """One Row per (d, band) of `runs` (studies.delay.run_one results of `target_tasks`)."""
    from tvsl_control.studies import delay
    out = []
    for d in delay.TARGET_DELAYS:
        for band in ('tight', 'wide', 'jitter'):
            mine = [r for r in runs if r['delay'] == d and delay.target_of(r)[0] == band]
            if not mine:
                continue
            target = delay.target_of(mine[0])[1]
            good = [r for r in mine if not r['diverged']]
            worst = max((float(np.max(np.abs(np.asarray(r['itae_ratio']) - 1.0))) * 100
                         for r in good), default=None)
            acc = max((float(np.max(r['acceleration_ratio'])) for r in good), default=None)
            rise = max((float(np.max(r['largest_rise'])) for r in good), default=None)
            what = (f'{arm_label}, d = {d}, {band}: worst joint\'s \\|ITAE / eq. (12) - 1\\| '
                    f'over {len(mine)} runs ({len(mine) - len(good)} diverged)'
                    + ('' if acc is None else f'; max \\|dde\\| {acc:.3f} a_max, largest rise '
                       f'{rise:.1e} rad'))
            out.append(Row('delay targets', what, worst, None, '%', target=_envelope(band, target),
                           met=all(delay.meets(r, target) for r in mine), samples=len(mine)))
    return out


@figure('delay_targets', title='Issue 10: the discrete TVSL\'s delay x inertia-error envelope, '
        'paper 000 and a 7-joint URDF arm (met / missed, not timings)', order=90)
def delay_targets(ctx) -> Result:
    from tools.readme_tables import DELAY_TARGETS_HEAD, delay_target_line
    from tvsl_control.studies import delay
    from tvsl_control.studies.runner import run_many
    t0 = time.perf_counter()
    runs = {}
    for arm in (None, delay.URDF_ARM):
        runs[arm] = run_many(delay.run_one, delay.target_tasks(arm), workers=2)
    # paper 000 again without the inertia estimate (FIXED_GAINS: the fixed-gain loop)
    fixed = run_many(delay.run_one, [dict(t, gains='fixed') for t in delay.target_tasks()],
                     workers=2)
    seconds = time.perf_counter() - t0
    rows = rows_of(runs[None], "paper 000's example") + rows_of(runs[delay.URDF_ARM],
                                                                 delay.URDF_ARM)
    rows += rows_of(fixed, "paper 000's example, no inertia estimate")
    tables = '\n\n'.join(
        f'{label}:\n\n' + '\n'.join(DELAY_TARGETS_HEAD + tuple(delay_target_line(r, worst=w)
                                                               for r in runs[arm]))
        for arm, label, w in ((None, "Paper 000's example (joints 1 / 2)", False),
                              (delay.URDF_ARM, f'{delay.URDF_ARM} (worst joint and its number)',
                               True)))
    tables += ("\n\nPaper 000's example without the inertia estimate (`FIXED_GAINS`, "
               'studies/delay.py: the fixed-gain loop of core/design/stability.py):\n\n'
               + '\n'.join(DELAY_TARGETS_HEAD + tuple(delay_target_line(r) for r in fixed)))
    details = f"""
Method: `studies.delay.run_one` for `target_tasks(arm)` ({len(runs[None])} runs per arm:
d in {delay.TARGET_DELAYS} x D^/D in {delay.TARGET_KAPPAS}, and the jitter runs), in-process,
T = 2 ms, the plant's delay = the declared one; paper 000's example 6 s, {delay.URDF_ARM}
(config/xarm7_tvsl.yaml) 3 s. Peaks and rises from {delay.SETTLE * 1e3:.0f} ms after the motion
start, 20 ms acceleration windows; eq. (12)'s J per joint from each joint's section-3 design.
{sum(len(v) for v in runs.values()) + len(fixed)} runs in {seconds:.0f} s on two workers (the last
{len(fixed)}: paper 000 again without the inertia estimate, which is on by default).
A row's figure is the worst joint's ITAE deviation over the band's runs; `met` is every run of
the band meeting the whole envelope (the target column). Every run:

{tables}
"""
    return Result(rows, details)
