"""Every figure, shared by itae_report and the studies: one joint per panel, labelled with units.

Figures follow the papers: errors, velocities and (windowed) accelerations as paper 000's
Figs. 2-4, torques and sliding variables as paper 001's Figs. 2-8.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .core import design as dz  # noqa: E402


def _panels(n: int, title: str):
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 2.3 * n + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(run, out_dir, limits=None, label: str = '') -> list[Path]:
    """Write errors, velocities, accelerations, torques and sliding variables as PNGs.

    Parameters
    ----------
    run : tvsl_control.report.Run
    out_dir : path
        Created if missing.
    limits : tvsl_control.report.Limits, optional
        Draws +-v_max, +-a_max and, with c_f, paper 000's ideal motion (eqs. 7-10).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(run.names)
    t = run.t
    e, de = run.q - run.q_d, run.dq - run.dq_d
    ta, dde = run.windowed_acceleration()
    e0 = e[0]
    ideal = None
    if limits is not None and limits.c_f is not None:
        ideal = []
        for i in range(n):
            if abs(e0[i]) < 1e-12:
                ideal.append(None)
                continue
            d = dz.design_line(e0[i], limits.v_max[i], limits.a_max[i], limits.c_f[i])
            ideal.append(dz.error_on_line(t, d.A, e0[i], d.c_f))
    sfx = f' ({label})' if label else ''
    paths = []
    specs = [
        ('errors', 'Tracking error e = q - q_d' + sfx, t, e, 'e [rad]', 0, None),
        ('velocities', 'Error velocity de' + sfx, t, de, 'de [rad/s]', 1, 'v_max'),
        ('accelerations', f'Error acceleration dde (mean over 20 ms)' + sfx, ta, dde,
         'dde [rad/s$^2$]', 2, 'a_max'),
        ('torques', 'Applied torque u' + sfx, t, run.u, 'u [N m]', None, None),
        ('sliding', 'Sliding variable s' + sfx, t, run.s, 's [rad/s]', None, None),
    ]
    for fname, title, x, y, ylabel, ideal_k, lim_name in specs:
        if not np.any(np.isfinite(y)):
            continue
        fig, axes = _panels(n, title)
        for i, ax in enumerate(axes):
            ax.plot(x, y[:, i], lw=1.0, label='measured')
            if ideal is not None and ideal_k is not None and ideal[i] is not None:
                ax.plot(t, ideal[i][ideal_k], 'k:', lw=1.2, label='paper 000 eqs. (7)-(10)')
            if limits is not None and lim_name is not None:
                lim = float(getattr(limits, lim_name)[i])
                if np.isfinite(lim):
                    for sgn in (1, -1):
                        ax.axhline(sgn * lim, color='r', ls='--', lw=0.8,
                                   label=lim_name if sgn > 0 else None)
            ax.set_ylabel(f'{run.names[i]}\n{ylabel}')
            ax.grid(True, alpha=0.3)
            ax.legend(loc='upper right', fontsize=7)
        axes[-1].set_xlabel('t [s] since the motion start')
        paths.append(_save(fig, out / f'{fname}.png'))
    return paths
