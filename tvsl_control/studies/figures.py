"""The studies' figures (tvsl_control.studies, tvsl_study): one joint per row, units on every
axis, one colour per law across every study.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.design import tvsl_lines
from ..plots import plt, save_figure

#: One colour per law, the same in every study figure.
LAW_STYLE = {
    'dlsmc': dict(color='tab:blue', marker='o', label='DLSMC (23)'),
    'dtsmc': dict(color='tab:red', marker='s', label='DTSMC (39)'),
    'tvsl_discrete': dict(color='tab:green', marker='o', label='TVSL, discrete law'),
    'tvsl': dict(color='tab:olive', marker='D', label='TVSL, law (5) as printed'),
    'fixed_constant_rate': dict(color='tab:purple', marker='^',
                                label='fixed line, constant-rate reaching'),
    'fixed_saturated': dict(color='tab:orange', marker='v',
                            label='fixed line, limit-saturated reaching'),
}
SHORT_NAME = {'dlsmc': 'DLSMC', 'dtsmc': 'DTSMC', 'tvsl_discrete': 'TVSL discrete',
              'tvsl': 'TVSL law (5)', 'fixed_constant_rate': 'fixed, constant rate',
              'fixed_saturated': 'fixed, saturated'}
#: Units of paper 001's SCARA joints (joint 3 is prismatic) and paper 000's planar arm.
SCARA_UNITS = ({'q': 'rad', 'u': 'N m'}, {'q': 'rad', 'u': 'N m'}, {'q': 'm', 'u': 'N'})


def _style(law: str, **over) -> dict:
    st = dict(LAW_STYLE.get(law, dict(color='k', marker='.', label=law)))
    st.update(over)
    return st


def _grid(rows: int, cols: int, title: str, width: float = 11.0, row_height: float = 2.6,
          sharex='col', sharey=False):
    fig, axes = plt.subplots(rows, cols, figsize=(width, row_height * rows + 0.9),
                             sharex=sharex, sharey=sharey, squeeze=False)
    fig.suptitle(title, fontsize=12)
    return fig, axes


def _finish(ax, xlabel=None, ylabel=None, legend=True, loc='best', fontsize=7.5):
    if xlabel:
        ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    ax.grid(True, which='both', alpha=0.25)
    if legend:
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            ax.legend(loc=loc, fontsize=fontsize, framealpha=0.85)


def _log_ticks(ax, ticks, axis='x'):
    """Plain-number major ticks on a log axis (0.002, 0.004, ... rather than 10^-2 only)."""
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter
    a = ax.xaxis if axis == 'x' else ax.yaxis
    a.set_major_locator(FixedLocator(ticks))
    fmt = ScalarFormatter()
    fmt.set_scientific(False)
    a.set_major_formatter(fmt)
    a.set_minor_formatter(NullFormatter())


def _plain_log_labels(ax, axis='y'):
    """Label a log axis with plain numbers at 1, 2, 5 x 10^k (no overlapping 3 x 10^0)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    a = ax.yaxis if axis == 'y' else ax.xaxis
    a.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    a.set_major_formatter(FuncFormatter(lambda v, _: f'{v:g}'))
    a.set_minor_formatter(NullFormatter())


def _arr(rows, key):
    return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)


def _figure_legend(fig, axes_list, groups=(), fontsize=8):
    """One legend below the panels with every distinct label of `axes_list`, one column per
    group of labels (labels starting with a prefix in `groups`; the rest in a last column).
    Returns the number of legend rows."""
    from matplotlib.lines import Line2D
    seen = {}
    for ax in axes_list:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in seen and not lab.startswith('_'):
                seen[lab] = h
    cols = [[lab for lab in seen if lab.startswith(g)] for g in groups]
    rest = [lab for lab in seen if not any(lab.startswith(g) for g in groups)]
    cols = [c for c in cols + [rest] if c]
    rows = max(len(c) for c in cols)
    handles, labels = [], []
    for c in cols:
        for i in range(rows):
            if i < len(c):
                handles.append(seen[c[i]])
                labels.append(c[i])
            else:
                handles.append(Line2D([], [], color='none'))
                labels.append('')
    fig.legend(handles, labels, loc='lower center', ncol=len(cols), fontsize=fontsize,
               frameon=False, bbox_to_anchor=(0.5, 0.0), columnspacing=2.0)
    return rows


def _save_with_legend(fig, path: Path, legend_rows: int, row_inches: float = 0.19) -> Path:
    h = fig.get_figheight()
    fig.tight_layout(rect=(0, (legend_rows * row_inches + 0.15) / h, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_sampling_study(result: dict, out_dir) -> list[Path]:
    """Paper 001, T sweep: error and sliding band against T (with eqs. 17, 34), Figs. 7-8."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    st, fd, series = result['settings'], result['findings'], result['series']
    laws = st['laws']
    runs = series['_runs']
    n = len(runs[laws[0]][0]['rms_error'])
    fig, axes = _grid(n, 2, 'Paper 001: sampling time T against tracking error and the '
                      'quasi-sliding band (steady state t >= '
                      f'{st["steady_state_from"]:g} s)', width=12.0, row_height=2.9)
    lo, hi = 0.002, 0.04
    for j in range(n):
        ax_e, ax_s = axes[j]
        unit = SCARA_UNITS[j]['q'] if n == 3 else 'rad'
        for law in laws:
            rr = runs[law]
            T = np.array([r['T'] for r in rr])
            pick = lambda k: np.array([np.nan if r[k] is None else r[k][j] for r in rr], float)
            c, mk = LAW_STYLE[law]['color'], LAW_STYLE[law]['marker']
            name = LAW_STYLE[law]['label'].split()[0]
            ax_e.loglog(T, pick('rms_error'), '-', marker=mk, ms=3.5, color=c, lw=1.2,
                        label=f'{name}: rms e, max|s| (measured)')
            ax_e.loglog(T, pick('max_abs_error'), ':', color=c, lw=1.0, label=f'{name}: max |e|')
            ax_s.loglog(T, pick('max_abs_s'), '-', marker=mk, ms=3.5, color=c, lw=1.2,
                        label=f'{name}: rms e, max|s| (measured)')
            ax_s.loglog(T, pick('band_eq17'), '--', color=c, lw=1.0,
                        label=f'{name}: band of eq. (17)')
            ax_s.loglog(T, pick('band_eq34'), ':', color=c, lw=1.3,
                        label=f'{name}: smallest band eq. (34) admits')
            tl = fd[law]['T_lost']
            if tl is not None:
                for ax in (ax_e, ax_s):
                    ax.axvline(tl, color=c, lw=2.0, alpha=0.45,
                               label=f'{name}: QSM lost from T = {tl * 1e3:.1f} ms')
            tm = fd[law]['t_max_eq34_per_joint'][j]
            if tm is not None:
                ax_s.axvline(tm, color=c, ls='-.', lw=1.0,
                             label=f'{name}: T_max of eq. (34) for the required band')
                others = [fd[x]['t_max_eq34_per_joint'][j] for x in laws if x != law]
                left = any(o is not None and o > tm for o in others)
                ax_s.annotate(f' {tm * 1e3:.1f} ms ', (tm, 0.98),
                              xycoords=('data', 'axes fraction'), color=c, fontsize=7,
                              va='top', ha='right' if left else 'left')
        ax_s.axhline(st['band_req'], color='k', lw=0.8, ls='-.',
                     label=f'required band {st["band_req"]:g} rad/s (Remark 4)')
        for ax in (ax_e, ax_s):
            ax.axvspan(lo, hi, color='0.85', alpha=0.35, lw=0,
                       label="paper's range of T (Figs. 7-8)")
        _finish(ax_e, ylabel=f'joint {j + 1}\ntracking error [{unit}]', legend=False)
        _finish(ax_s, ylabel=f'joint {j + 1}\nmax |s| [{unit}/s]', legend=False)
    for ax in axes.ravel():
        _log_ticks(ax, (0.002, 0.004, 0.01, 0.02, 0.04, 0.1))
    axes[0, 0].set_title('tracking error, steady state', fontsize=10)
    axes[0, 1].set_title('sliding variable: measured, eq. (17), eq. (34)', fontsize=10)
    axes[-1, 0].set_xlabel('sample time T [s]')
    axes[-1, 1].set_xlabel('sample time T [s]')
    groups = [LAW_STYLE[law]['label'].split()[0] + ':' for law in laws]
    k = _figure_legend(fig, [axes[0, 0], axes[0, 1]], groups)
    paths = [_save_with_legend(fig, out / 'sampling.png', k)]

    # Figs. 7-8: joint 2's position and sliding variable at T = 4 ms, 40 ms and the first loss
    j = 1 if n > 1 else 0
    fig, axes = _grid(3, len(laws), "Paper 001 Figs. 7-8: joint 2 at the paper's two sample "
                      'times, and at the first T of the sweep whose QSM is lost', width=12.0,
                      row_height=2.6, sharex=True)
    colours = ('tab:green', 'tab:blue')
    for col, law in enumerate(laws):
        ser = series[law]
        ax_q, ax_s, ax_l = axes[:, col]
        items = sorted(ser['runs'].items())
        ax_q.plot(items[0][1]['t'], items[0][1]['q_d'][:, j], 'k--', lw=1.0, label='reference q_d')
        k = 0
        for T, sr in items:
            lost = ser['lost'] is not None and abs(T - ser['lost']) < 1e-12
            lab = f'T = {T * 1e3:.4g} ms' + (' (QSM lost)' if lost else '')
            colour = 'tab:red' if lost else colours[k % 2]
            ax_q.plot(sr['t'], sr['q'][:, j], color=colour, lw=1.0, label=lab)
            if lost:
                ax_l.plot(sr['t'], sr['s'][:, j], color=colour, lw=0.8, label=lab)
            else:
                ax_s.plot(sr['t'], sr['s'][:, j], color=colour, lw=0.7, label=lab)
                k += 1
        ax_q.set_title(LAW_STYLE[law]['label'], fontsize=10)
        _finish(ax_q, ylabel='q_2 [rad]', loc='lower left')
        _finish(ax_s, ylabel='s_2 [rad/s]', loc='lower right')
        _finish(ax_l, xlabel='t [s]', ylabel='s_2 [rad/s]', loc='lower right')
    paths.append(save_figure(fig, out / 'sampling_time_series.png'))
    return paths


def plot_fixed_line_study(result: dict, out_dir, t_end: float = 4.0) -> list[Path]:
    """Paper 000: TVSL vs fixed lines -- e, de, dde per joint (as Figs. 2-4), and the numbers."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ser, st = result['series'], result['settings']
    laws = [law for law in st['laws'] if ser['runs'].get(law) is not None]
    lim = ser['limits']
    n = len(lim['v_max'])
    fig, axes = _grid(3, n, 'Paper 000: time-varying line vs time-invariant line of the same '
                      'final slope, same limits (T = 2 ms)', width=12.0, row_height=2.7)
    rows = (('e', 't', 'e [rad]', None), ('de', 't', 'de [rad/s]', 'v_max'),
            ('dde', 't_a', 'dde [rad/s$^2$] (20 ms mean)', 'a_max'))
    for i, (key, tkey, ylabel, lname) in enumerate(rows):
        for j in range(n):
            ax = axes[i, j]
            for law in laws:
                sr = ser['runs'][law]
                keep = sr[tkey] <= t_end
                sty = _style(law)
                printed = law == 'tvsl'  # law (5) chatters: thin, underneath
                ax.plot(sr[tkey][keep], sr[key][keep, j], color=sty['color'],
                        lw=0.6 if printed else 1.3, alpha=0.55 if printed else 1.0,
                        zorder=1 if printed else 2, label=sty['label'])
            if lname:
                for sg in (1, -1):
                    ax.axhline(sg * lim[lname][j], color='k', ls=':', lw=1.0,
                               label='limits +-v_max, +-a_max' if sg > 0 else None)
            if i == 0:
                ax.set_title(f'joint {j + 1}', fontsize=10)
            _finish(ax, ylabel=ylabel if j == 0 else None, legend=False)
            if i == 2:
                ax.set_xlabel('t [s] since the motion start')
    k = _figure_legend(fig, [axes[1, 0]])
    paths = [_save_with_legend(fig, out / 'fixed_line.png', k)]

    # the numbers: ITAE / eq. (12), peaks / limits, and the e(0) sweep
    fd = result['findings']['paper_example']
    fig, axes = _grid(2, n, 'Paper 000: ITAE and peaks side by side (top), ITAE against the '
                      'initial error (bottom)', width=12.0, row_height=3.2, sharex=False)
    groups = ('ITAE / eq. (12) of TVSL', 'max |de| / v_max', 'max |dde| / a_max')
    width = 0.8 / max(len(laws), 1)
    for j in range(n):
        ax = axes[0, j]
        j12 = fd[laws[0]]['itae_closed_form'][j] if laws[0].startswith('tvsl') else 1.0
        for li, law in enumerate(laws):
            f = fd[law]
            vals = [f['itae'][j] / j12, f['velocity_ratio'][j], f['acceleration_ratio'][j]]
            x = np.arange(3) + (li - (len(laws) - 1) / 2) * width
            sty = _style(law)
            bars = ax.bar(x, vals, width * 0.92, color=sty['color'], label=sty['label'])
            for b, v in zip(bars, vals):
                ax.text(b.get_x() + b.get_width() / 2, v, f'{v:.3f}', ha='center', va='bottom',
                        fontsize=6.5, rotation=90)
        ax.axhline(1.0, color='k', lw=0.8, ls=':')
        ax.set_xticks(np.arange(3))
        ax.set_xticklabels(groups, fontsize=8)
        ax.set_ylim(0, 1.45)
        ax.set_title(f'joint {j + 1}: e(0) = {fd[laws[0]]["e0"][j]:.4g} rad '
                     f'(paper\'s example)', fontsize=10)
        _finish(ax, ylabel='ratio [-]' if j == 0 else None, legend=False)
        ax = axes[1, j]
        cv = ser['curves']
        ref = np.asarray(cv['tvsl'])[:, j]
        for law in ('fixed_constant_rate', 'fixed_saturated'):
            sty = _style(law)
            ax.semilogx(cv['scale'], np.asarray(cv[law])[:, j] / ref, color=sty['color'],
                        lw=1.2, label=f'{sty["label"]} (closed form)')
        ax.axhline(1.0, color=LAW_STYLE['tvsl_discrete']['color'], lw=1.2,
                   label='TVSL, eq. (12) (= 1)')
        sw = ser['sweep']
        if 'tvsl_discrete' in sw:
            base = np.asarray(sw['tvsl_discrete']['itae'])[:, j]
            for law in laws:
                if law == 'tvsl_discrete':
                    continue
                sty = _style(law)
                ax.semilogx(sw[law]['scale'], np.asarray(sw[law]['itae'])[:, j] / base,
                            ls='none', marker=sty['marker'], color=sty['color'], ms=6,
                            mfc='none' if law == 'tvsl' else sty['color'],
                            label=f'{sty["label"]}, closed loop / TVSL discrete closed loop')
        ax.axvline(1.0, color='0.5', lw=0.8, ls='--', label="paper's e(0)")
        _finish(ax, xlabel='initial error scale e(0) / e(0) of the paper [-]',
                ylabel='ITAE / ITAE of the TVSL [-]' if j == 0 else None, legend=False)
    k = _figure_legend(fig, [axes[0, 0], axes[1, 0]], groups=('TVSL', 'fixed'))
    paths.append(_save_with_legend(fig, out / 'fixed_line_metrics.png', k))
    return paths


def plot_landscape_study(result: dict, out_dir) -> list[Path]:
    """Paper 000: J(A) of eq. (12) per joint, limits, A_opt and the closed-loop ITAE points."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    st, fd, curves = result['settings'], result['findings'], result['series']['curves']
    lim = fd['limits']
    n = len(lim)
    H = st['duration']
    fig, axes = plt.subplots(2, n, figsize=(12.0, 7.6), sharex='col', squeeze=False,
                             gridspec_kw={'height_ratios': (3, 1.3)})
    fig.suptitle('Paper 000: ITAE landscape J(A) of eq. (12), constraint boundaries and '
                 'closed-loop points (T = 2 ms)', fontsize=12)
    twins = []
    for j in range(n):
        ax, axr = axes[0, j], axes[1, j]
        cv, L = curves[j], lim[j]
        A = np.asarray(cv['A'])
        ax.loglog(A, cv['J_H'], 'k-', lw=1.4, label=f'J(A), eq. (12) integrated to H = {H:g} s')
        ax.loglog(A, cv['J_inf'], color='0.55', ls='--', lw=1.0, label='J(A), eq. (12), H = inf')
        x_hi = A[-1]
        if math.isfinite(L['A_v']):
            ax.axvspan(L['A_v'], x_hi, color='tab:red', alpha=0.10, lw=0,
                       label='|de| > v_max (peak of eqs. 8/10)')
            ax.axvline(L['A_v'], color='tab:red', lw=1.0, ls='-.',
                       label='A_v: velocity boundary')
        ax.axvspan(L['A_a'], x_hi, color='tab:blue', alpha=0.10, lw=0,
                   label='|dde| > a_max (A |e(0)|, sec. 3.2)')
        ax.axvline(L['A_a'], color='tab:blue', lw=1.0, ls='-.', label='A_a: acceleration boundary')
        if 'A_tau' in L:  # torque boundary (core/design/torque.py), on a twin axis
            twins.append(_torque_boundary(ax, L, cv, x_hi))
        j_opt = tvsl_lines.itae(L['A_opt'], L['e0'], L['c_f'], horizon=H)
        ax.loglog([L['A_opt']], [j_opt], marker='*', ms=16, color='gold', mec='k', ls='none',
                  zorder=5, label='A_opt of eqs. (14)-(23)')
        ax.annotate(f"A_opt = {L['A_opt']:.4g} 1/s$^2$\n(branch {L['branch']})\n"
                    f"J = {j_opt:.4g} rad s$^2$", (L['A_opt'], j_opt), xytext=(12, 18),
                    textcoords='offset points', fontsize=8,
                    arrowprops=dict(arrowstyle='-', color='0.4'))
        for law in reversed(st['laws']):  # law (5) first: the discrete law's points on top
            pts = [r for r in result['rows'] if r['law'] == law and r['joint'] == j + 1]
            sty = _style(law)
            met = [r for r in pts
                   if r['velocity_ratio'] <= 1.01 and r['acceleration_ratio'] <= 1.02]
            bad = [r for r in pts if r not in met]
            for grp, filled, suffix in ((met, True, 'limits met'), (bad, False, 'limits exceeded')):
                if not grp:
                    continue
                ax.loglog([r['A'] for r in grp], [r['itae'] for r in grp], ls='none',
                          marker=sty['marker'], ms=7, color=sty['color'],
                          mfc=sty['color'] if filled else 'none',
                          mew=1.4, label=f"{sty['label']}, closed loop ({suffix})")
            axr.semilogx([r['A'] for r in pts], [100.0 * (r['ratio'] - 1.0) for r in pts],
                         marker=sty['marker'], color=sty['color'], ls='-', lw=0.8, ms=5,
                         label='_residual')
        axr.axhspan(-1.0, 1.0, color='0.85', alpha=0.6, lw=0, label='+-1 %')
        axr.axhline(0.0, color='k', lw=0.8)
        axr.axvline(L['A_opt'], color='goldenrod', lw=1.0)
        ax.set_title(f"joint {j + 1}: e(0) = {L['e0']:.4g} rad, v_max = {L['v_max']:g} rad/s, "
                     f"a_max = {L['a_max']:g} rad/s$^2$, c_f = {L['c_f']:g} 1/s", fontsize=9)
        _plain_log_labels(ax, 'y')
        _finish(ax, ylabel='ITAE J [rad s$^2$]' if j == 0 else None, legend=False)
        _finish(axr, xlabel='line rotation rate A [1/s$^2$]',
                ylabel='closed loop / eq. (12) - 1 [%]' if j == 0 else None, legend=False)
        axr.set_xlim(A[0], A[-1])
    k = _figure_legend(fig, [axes[0, 0], axes[1, 0], *twins[:1]], groups=('J(A)', 'TVSL'))
    return [_save_with_legend(fig, out / 'landscape.png', k)]


def _torque_boundary(ax, L, cv, x_hi):
    """Peak torque of the designed motion (right axis), the limit and A_tau on a landscape panel."""
    if L['A_tau'] < x_hi:
        ax.axvspan(L['A_tau'], x_hi, color='tab:purple', alpha=0.10, lw=0,
                   label='|u| > effort limit on a joint (RNEA along eqs. 7-10)')
        ax.axvline(L['A_tau'], color='tab:purple', lw=1.0, ls='-.',
                   label='A_tau: torque boundary (common multiple of A_opt)')
    axt = ax.twinx()
    axt.loglog(cv['A_torque'], cv['peak_torque'], color='tab:purple', lw=1.0, ls=':',
               label='peak |u| of the designed motion (right axis)')
    axt.axhline(L['effort_limit'], color='tab:purple', lw=0.8, ls='--',
                label='effort limit (right axis)')
    axt.set_ylabel('peak |u| [N m]', color='tab:purple', fontsize=8)
    axt.tick_params(axis='y', labelcolor='tab:purple', labelsize=7)
    return axt


SCENARIO_LABEL = {'paper001_dlsmc': 'SCARA', 'paper001_dtsmc': 'SCARA', 'paper000': 'planar'}


def plot_robustness_study(result: dict, out_dir) -> list[Path]:
    """Monte Carlo distributions per law and joint (box plots), and the factor sensitivities."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    st, fd, rows = result['settings'], result['findings'], result['rows']
    laws = st['laws']
    n = max(r['joint'] for r in rows)
    metrics = (('itae', 'ITAE [rad s$^2$]', 'ITAE [m s$^2$]'),
               ('max_abs_torque', 'max |u| [N m]', 'max |u| [N]'),
               ('chattering_rate_steady', 'chattering: TV(u) per s,\nt >= 3 s [N m/s]',
                'chattering: TV(u) per s,\nt >= 3 s [N/s]'))
    fig, axes = _grid(len(metrics), n, f'Monte Carlo over model errors, disturbance and friction '
                      f'({st["samples_per_law"]} draws per law, the same draws for every law)',
                      width=13.0, row_height=3.0, sharex=False)
    for i, (key, label, label_prismatic) in enumerate(metrics):
        for j in range(n):
            ax = axes[i, j]
            data, names, colours = [], [], []
            for law in laws:
                v = np.array([r[key] for r in rows if r['law'] == law and r['joint'] == j + 1
                              and r[key] is not None], dtype=float)
                v = v[np.isfinite(v) & (v > 0)]
                if v.size == 0:
                    continue
                data.append(v)
                sc = SCENARIO_LABEL.get(st['scenarios'][law], '')
                nd = fd[law]['diverged']
                names.append(f"{SHORT_NAME.get(law, law)}\n({sc})"
                             + (f'\n{nd} diverged' if nd else ''))
                colours.append(LAW_STYLE[law]['color'])
            if not data:
                ax.set_visible(False)
                continue
            bp = ax.boxplot(data, whis=(5, 95), showfliers=True, patch_artist=True,
                            widths=0.55, flierprops=dict(marker='.', ms=3, alpha=0.5))
            for patch, c in zip(bp['boxes'], colours):
                patch.set_facecolor(c)
                patch.set_alpha(0.45)
            for med in bp['medians']:
                med.set_color('k')
            ax.set_xticks(np.arange(1, len(names) + 1))
            ax.set_xticklabels(names, fontsize=7)
            ax.set_yscale('log')
            lo_, hi_ = ax.get_ylim()
            if hi_ / lo_ < 150:
                _plain_log_labels(ax, 'y')
            if i == 0:
                ax.set_title(f'joint {j + 1}', fontsize=10)
            prismatic = (j == 2)
            _finish(ax, ylabel=label_prismatic if prismatic else label, legend=False)
    fig.text(0.5, 0.005, 'boxes: quartiles and median; whiskers: 5th-95th percentile; dots: '
             'the rest. Joint 3 (SCARA, prismatic) only exists for DLSMC/DTSMC.',
             ha='center', fontsize=8, color='0.3')
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.savefig(out / 'robustness.png', dpi=110)
    plt.close(fig)
    paths = [out / 'robustness.png']

    # sensitivity: median ITAE of the top third of each factor over that of the bottom third
    factors = list(st['factors']) + ['abs_viscous_mismatch']
    fig, ax = plt.subplots(figsize=(12.0, 4.8))
    width = 0.8 / len(laws)
    for k, law in enumerate(laws):
        eff = fd[law]['effect_itae_total_top_vs_bottom_third']
        x = np.arange(len(factors)) + (k - (len(laws) - 1) / 2) * width
        v = np.array([eff.get(f, np.nan) for f in factors], dtype=float)
        ok = np.isfinite(v) & (v > 0)
        ax.bar(x[ok], v[ok] - 1.0, width * 0.92, bottom=1.0, color=LAW_STYLE[law]['color'],
               label=f"{SHORT_NAME.get(law, law)} "
                     f"({SCENARIO_LABEL.get(st['scenarios'][law], '')})")
    ax.axhline(1.0, color='k', lw=0.8)
    ax.set_yscale('log')
    ax.set_xticks(np.arange(len(factors)))
    names = {'inertia': 'D^ factor', 'coriolis': 'C^ factor', 'gravity': 'G^ factor',
             'friction_estimate': 'F^ factor', 'disturbance': 'disturbance\namplitude',
             'plant_viscous': 'plant viscous\nfriction', 'plant_coulomb': 'plant Coulomb\nfriction',
             'abs_viscous_mismatch': '|F_v / F^_v - 1|\n(SCARA)'}
    ax.set_xticklabels([names.get(f, f) for f in factors], fontsize=8)
    ax.set_title('Which error matters: median ITAE (summed over joints) of the runs in the top '
                 'third of a factor\'s range / that of the bottom third (Spearman rho in '
                 'robustness.json)', fontsize=10)
    _finish(ax, xlabel='factor (ranges in robustness.json settings.draws)',
            ylabel='ITAE ratio, top / bottom third [-]', loc='upper left')
    fig.tight_layout()
    fig.savefig(out / 'robustness_sensitivity.png', dpi=110)
    plt.close(fig)
    paths.append(out / 'robustness_sensitivity.png')
    return paths


def plot_chattering_study(result: dict, out_dir) -> list[Path]:
    """Eq. (47): chattering index against tracking error per joint; torque excerpts."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    st, rows = result['settings'], result['rows']
    laws = st['laws']
    n = max(r['joint'] for r in rows)
    fig, axes = _grid(1, n, 'Paper 001 eq. (47): sign vs boundary layer s / (|s| + delta) '
                      f'(T = 2 ms, steady state t >= {st["steady_state_from"]:g} s)',
                      width=13.0, row_height=4.4, sharex=False)
    for j in range(n):
        ax = axes[0, j]
        unit = SCARA_UNITS[j] if n == 3 else SCARA_UNITS[0]
        for law in laws:
            pts = sorted((r for r in rows if r['law'] == law and r['joint'] == j + 1),
                         key=lambda r: r['delta'])
            x = [r['rms_error'] for r in pts]
            y = [r['chattering_rate'] for r in pts]
            sty = _style(law)
            ax.loglog(x, y, '-', color=sty['color'], marker=sty['marker'], ms=4, lw=1.0,
                      label=f"{sty['label']}, boundary layer delta > 0")
            ax.loglog(x[:1], y[:1], ls='none', marker='*', ms=14, color=sty['color'], mec='k',
                      label=f"{sty['label']}, sign (delta = 0)")
            for r in pts[1:]:
                ax.annotate(f"{r['delta']:.2g}", (r['rms_error'], r['chattering_rate']),
                            xytext=(3, 3), textcoords='offset points', fontsize=6.5,
                            color=sty['color'], rotation=40)
        ax.set_title(f'joint {j + 1} (numbers: delta [{unit["q"]}/s])', fontsize=10)
        _finish(ax, xlabel=f'rms tracking error [{unit["q"]}]',
                ylabel=f'chattering index: TV(u) per second [{unit["u"]}/s]', legend=False)
    k = _figure_legend(fig, [axes[0, 0]], groups=[LAW_STYLE[law]['label'] for law in laws])
    paths = [_save_with_legend(fig, out / 'chattering.png', k)]

    ser = result['series']
    fig, axes = _grid(n, len(laws), 'Torque over one second of the steady state: sign vs '
                      'boundary layer (eq. 47)', width=12.0, row_height=2.4, sharex=True)
    for col, law in enumerate(laws):
        for j in range(n):
            ax = axes[j, col]
            unit = SCARA_UNITS[j] if n == 3 else SCARA_UNITS[0]
            for k, (d, sr) in enumerate(sorted(ser[law].items())):
                lab = 'sign (delta = 0)' if d == 0 else f'boundary layer delta = {d:g} rad/s'
                ax.plot(sr['t'], sr['u'][:, j], lw=0.7 if d == 0 else 1.4,
                        color='0.55' if d == 0 else LAW_STYLE[law]['color'], label=lab)
            if j == 0:
                ax.set_title(LAW_STYLE[law]['label'], fontsize=10)
            _finish(ax, ylabel=f'u_{j + 1} [{unit["u"]}]', legend=(j == 0), loc='upper right')
        axes[-1, col].set_xlabel('t [s]')
    paths.append(save_figure(fig, out / 'chattering_torque.png'))
    return paths
