"""The figures of a run (itae_report --plot, make demo): one joint per panel, labelled with units.

Figures follow the papers: errors, velocities and (windowed) accelerations as paper 000's
Figs. 2-4, torques and sliding variables as paper 001's Figs. 2-8. The studies' figures are
in studies/figures.py, built on the same `save_figure`.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .core.design import tvsl_lines  # noqa: E402


def _panels(n: int, title: str):
    height = 2.3 * n + 0.6
    fig, axes = plt.subplots(n, 1, figsize=(7.5, height), sharex=True, squeeze=False)
    fig.suptitle(title)
    # fixed margins [in] for the title, two-line y labels and the x label: tight_layout
    # measured every text of the figure first, a third of --plot's time
    fig.subplots_adjust(left=1.05 / 7.5, right=1 - 0.15 / 7.5, bottom=0.5 / height,
                        top=1 - 0.45 / height, hspace=0.12)
    return fig, axes[:, 0]


def save_figure(fig, path: Path, tight: bool = True) -> Path:
    """Write `fig` as a PNG at the figures' 110 dpi and close it."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(run, out_dir, limits=None, label: str = '', prismatic=()) -> list[Path]:
    """Write positions, errors, velocities, accelerations, torques and sliding variables as PNGs.

    Parameters
    ----------
    run : tvsl_control.core.sim.result.SimResult
    out_dir : path
        Created if missing.
    limits : tvsl_control.report.Limits, optional
        Draws +-v_max, +-a_max and, with c_f, paper 000's ideal motion (eqs. 7-10).
    prismatic : sequence of bool, optional
        Per joint: True for a prismatic joint (units m, N instead of rad, N m).
    """
    ta, dde = run.windowed_acceleration()
    t = run.t
    series = {'q': (t, run.q), 'q_d': (t, run.q_d), 'e': (t, run.q - run.q_d),
              'de': (t, run.dq - run.dq_d), 'dde': (ta, dde), 'u': (t, run.u), 's': (t, run.s)}
    return plot_series(series, run.names, out_dir, limits, label, prismatic,
                       e0=run.q[0] - run.q_d[0])


def plot_series(series: dict, names, out_dir, limits=None, label: str = '', prismatic=(),
                e0=None, starts=()) -> list[Path]:
    """`plot_run`'s figures from {series: (x [s], y (m, n))} (q, q_d, e, de, dde, u, s): a
    run's arrays or the bounded envelopes of tvsl_control.envelope. `e0` (one motion) draws
    paper 000's ideal motion with `limits.c_f`; `starts` [s] marks motion starts."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(names)
    ideal = None
    if limits is not None and limits.c_f is not None and e0 is not None:
        t = np.unique(series['e'][0])
        ideal = []
        for i in range(n):
            if abs(e0[i]) < 1e-12:
                ideal.append(None)
                continue
            d = tvsl_lines.design_line(e0[i], limits.v_max[i], limits.a_max[i], limits.c_f[i])
            ideal.append((t, tvsl_lines.error_on_line(t, d.A, e0[i], d.c_f)))
    sfx = f' ({label})' if label else ''
    lin = [bool(p) for p in prismatic] + [False] * (n - len(prismatic))
    unit = lambda i, ang, ln: ln if lin[i] else ang  # noqa: E731
    paths = []
    specs = [
        ('positions', 'Tracking: q and q_d' + sfx, 'q', ('q', 'rad', 'm'), None, None),
        ('errors', 'Tracking error e = q - q_d' + sfx, 'e', ('e', 'rad', 'm'), 0, None),
        ('velocities', 'Error velocity de' + sfx, 'de', ('de', 'rad/s', 'm/s'), 1, 'v_max'),
        ('accelerations', 'Error acceleration dde (mean over 20 ms)' + sfx, 'dde',
         ('dde', 'rad/s$^2$', 'm/s$^2$'), 2, 'a_max'),
        ('torques', 'Applied torque u' + sfx, 'u', ('u', 'N m', 'N'), None, None),
        ('sliding', 'Sliding variable s' + sfx, 's', ('s', 'rad/s', 'm/s'), None, None),
    ]
    for fname, title, key, (sym, ang, ln), ideal_k, lim_name in specs:
        x, y = series[key]
        if not np.any(np.isfinite(y)):
            continue
        fig, axes = _panels(n, title)
        for i, ax in enumerate(axes):
            ylabel = f'{sym} [{unit(i, ang, ln)}]'
            ax.plot(x, y[:, i], lw=1.0, label='measured' if fname != 'positions' else 'q')
            if fname == 'positions':
                xd, yd = series['q_d']
                ax.plot(xd, yd[:, i], 'k--', lw=1.0, label='q_d')
            if ideal is not None and ideal_k is not None and ideal[i] is not None:
                ax.plot(ideal[i][0], ideal[i][1][ideal_k], 'k:', lw=1.2,
                        label='paper 000 eqs. (7)-(10)')
            if limits is not None and lim_name is not None:
                lim = float(getattr(limits, lim_name)[i])
                if np.isfinite(lim):
                    for sgn in (1, -1):
                        ax.axhline(sgn * lim, color='r', ls='--', lw=0.8,
                                   label=lim_name if sgn > 0 else None)
            if len(starts):
                # one collection for every start: an axvline each (21 motions x 18 axes)
                # was a tenth of --plot's time
                ax.vlines(starts, 0, 1, transform=ax.get_xaxis_transform(), colors='0.5',
                          linestyles=':', lw=0.8, label='motion start')
            ax.set_ylabel(f'{names[i]}\n{ylabel}')
            ax.grid(True, alpha=0.3)
            ax.legend(loc='upper right', fontsize=7)
        axes[-1].set_xlabel('t [s] since the motion start' if not starts else
                            't [s] since the first motion start (motions end to end)')
        paths.append(save_figure(fig, out / f'{fname}.png', tight=False))
    return paths
