"""Registry, statistics, machine description and the BENCHMARKS.md writer of the bench suite."""
from __future__ import annotations

import cProfile
import io
import os
import platform
import pstats
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np


# ============================================================== registry

@dataclass
class Context:
    """What a figure function gets: the mode and a scratch directory."""

    quick: bool
    tmpdir: str
    log: Callable[[str], None] = print


@dataclass
class Row:
    """One line of the table: a measured figure beside its baseline and target.

    ``median`` / ``p99`` are in ``unit``; the baseline's likewise (None: no baseline).
    ``met``: True / False against the target, None when the row has no target.
    """

    figure: str
    what: str
    median: float
    p99: float
    unit: str
    baseline: str = '-'
    baseline_median: Optional[float] = None
    baseline_p99: Optional[float] = None
    target: str = '-'
    met: Optional[bool] = None
    samples: int = 0
    note: str = ''


@dataclass
class Result:
    rows: list
    details: str = ''


@dataclass
class Figure:
    name: str
    title: str
    order: int
    fn: Callable[[Context], Result]
    quick_note: str = ''


REGISTRY: list[Figure] = []


def figure(name: str, *, title: str, order: int = 100, quick_note: str = ''):
    """Register `fn(ctx) -> Result` as the figure `name` (run in `order`)."""
    def wrap(fn):
        if any(f.name == name for f in REGISTRY):
            raise ValueError(f'figure {name!r} registered twice')
        REGISTRY.append(Figure(name, title, order, fn, quick_note))
        REGISTRY.sort(key=lambda f: (f.order, f.name))
        return fn
    return wrap


# ============================================================== statistics

def median_p99(samples) -> tuple[float, float]:
    a = np.asarray(samples, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 99))


def time_calls(fn: Callable[[], object], *, samples: int, warmup: int = 50) -> np.ndarray:
    """Wall time [s] of `samples` single calls of fn (perf_counter_ns around each call)."""
    for _ in range(warmup):
        fn()
    out = np.empty(samples)
    clock = time.perf_counter_ns
    for i in range(samples):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out * 1e-9


def time_runs(fn: Callable[[], object], repeat: int) -> np.ndarray:
    """Wall time [s] of `repeat` whole runs of fn."""
    out = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def profile_text(fn: Callable[[], object], top: int = 12, sort: str = 'tottime') -> str:
    """cProfile of one call of fn: the `top` functions by `sort`, as text."""
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    buf = io.StringIO()
    st = pstats.Stats(prof, stream=buf).strip_dirs().sort_stats(sort)
    st.print_stats(top)
    lines = buf.getvalue().splitlines()
    keep = [ln for ln in lines if ln.strip() and not ln.startswith(('   Ordered', '   List'))]
    return '\n'.join(keep[-(top + 2):])


# ============================================================== the machine

def _read(path: str) -> str:
    try:
        with open(path) as fh:
            return fh.read()
    except OSError:
        return ''


def _version(dist: str) -> str:
    try:
        from importlib.metadata import version
        return version(dist)
    except Exception:  # not installed
        return 'not installed'


def machine() -> dict:
    """CPU, cores, memory, OS, Python and library versions, BLAS-related environment."""
    cpuinfo = _read('/proc/cpuinfo')
    model = next((ln.split(':', 1)[1].strip() for ln in cpuinfo.splitlines()
                  if ln.startswith('model name')), platform.processor() or 'unknown')
    flags = next((ln.split(':', 1)[1].split() for ln in cpuinfo.splitlines()
                  if ln.startswith('flags')), [])
    simd = [f for f in ('avx2', 'fma', 'avx512f') if f in flags]
    mem = next((ln.split()[1] for ln in _read('/proc/meminfo').splitlines()
                if ln.startswith('MemTotal:')), None)
    try:
        affinity = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = os.cpu_count()
    import numpy
    blas = ''
    try:
        cfg = numpy.show_config(mode='dicts')
        b = cfg.get('Build Dependencies', {}).get('blas', {})
        blas = f"{b.get('name', '?')} {b.get('version', '')}".strip()
    except Exception:
        pass
    env = {k: os.environ[k] for k in sorted(os.environ)
           if k.startswith(('OPENBLAS', 'OMP_', 'MKL_')) or k == 'PYTHONHASHSEED'}
    return {
        'cpu': model,
        'simd': ' '.join(simd) or '-',
        'cores': f'{os.cpu_count()} logical, {affinity} usable',
        'memory': f'{int(mem) / 1024 ** 2:.1f} GiB' if mem else 'unknown',
        'os': f'{platform.system()} {platform.release()}',
        'python': f'{platform.python_implementation()} {platform.python_version()}',
        'numpy': f'{numpy.__version__} (BLAS: {blas or "?"})',
        'pinocchio': _version('pin'),
        'mcap': _version('mcap'),
        'mcap-ros2-support': _version('mcap-ros2-support'),
        'rclpy': _version('ros-jazzy-rclpy'),
        'BLAS environment': ', '.join(f'{k}={v}' for k, v in env.items()) or 'none set',
        'load average at start': ' '.join(f'{x:.2f}' for x in os.getloadavg()),
        'speed probe at start': speed_probe(),
    }


def speed_probe() -> str:
    """How fast this machine runs the kinds of work the figures are made of: a pure-Python
    loop and one numpy call on a 3-vector (best of 5), and a large memory copy (median of 5). Machines of this kind run on different
    hosts (an Intel Xeon with avx512 on 2026-12-12, an AMD EPYC without it on 2026-12-17: a
    numpy call ~3x apart): compare figures across runs only through their same-run baselines,
    or scaled by these."""
    import numpy
    a = numpy.ones(3)

    def best(fn, n):
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            fn(n)
            times.append((time.perf_counter() - t0) / n)
        return min(times)

    def loop(n):
        s = 0
        for i in range(n):
            s += i

    def np_add(n):
        for _ in range(n):
            a + a
    # memory traffic: what the bag reader and the batch are bound by, and what a neighbour on
    # a shared host can slow while the two probes above stay put (2026-12-17: the batch's
    # single-run baseline 40 % slower between two runs, the loop probe 27 -> 28 ns)
    src = numpy.ones(32 << 20)                      # 256 MB, touched before timing
    dst = numpy.empty_like(src)
    copies = []
    for _ in range(5):
        t0 = time.perf_counter()
        numpy.copyto(dst, src)
        copies.append(src.nbytes / (time.perf_counter() - t0) / 1e9)
    del src, dst
    return (f'{best(loop, 1_000_000) * 1e9:.0f} ns per Python loop iteration (s += i), '
            f'{best(np_add, 100_000) * 1e9:.0f} ns per numpy 3-vector add, '
            f'{numpy.median(copies):.1f} GB/s memory copy (256 MB, median of 5)')


def git_commit() -> str:
    import subprocess
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                             text=True, cwd=os.path.dirname(os.path.abspath(__file__)),
                             timeout=10)
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               capture_output=True, text=True, timeout=10,
                               cwd=os.path.dirname(os.path.abspath(__file__)))
        return out.stdout.strip() + (' (with uncommitted changes)' if dirty.stdout.strip()
                                     else '')
    except Exception:
        return 'unknown'


# ============================================================== output

def fmt(x: Optional[float], unit: str) -> str:
    if x is None:
        return '-'
    if unit in ('us', 's', 'MB'):
        return f'{x:.1f} {unit}' if abs(x) >= 10 else f'{x:.2f} {unit}'
    if unit == 'x':
        return f'{x:.1f}x'
    return f'{x:.3g} {unit}'


def table(rows: list[Row]) -> str:
    head = ('| figure | measured | median | p99 | baseline (same run) | baseline median | '
            'baseline p99 | target | met |')
    lines = [head, '|' + '---|' * 9]
    for r in rows:
        met = '-' if r.met is None else ('yes' if r.met else '**no**')
        lines.append(f'| {r.figure} | {r.what} | {fmt(r.median, r.unit)} | {fmt(r.p99, r.unit)} '
                     f'| {r.baseline} | {fmt(r.baseline_median, r.unit)} | '
                     f'{fmt(r.baseline_p99, r.unit)} | {r.target} | {met} |')
    return '\n'.join(lines)


def text_table(rows: list[Row]) -> str:
    out = []
    for r in rows:
        met = '' if r.met is None else ('  MET' if r.met else '  MISSED')
        base = '' if r.baseline_median is None else (
            f'   baseline {fmt(r.baseline_median, r.unit)} / {fmt(r.baseline_p99, r.unit)}')
        out.append(f'{r.figure:>18} {r.what:<46} {fmt(r.median, r.unit):>10} '
                   f'{fmt(r.p99, r.unit):>10}{base}  target {r.target}{met}')
    return '\n'.join(out)


def markdown(rows: list[Row], details: list[tuple[Figure, Result]], *, mach: dict, argv: list,
             elapsed: float, quick: bool, extra: str = '') -> str:
    lines = [
        '# Benchmarks',
        '',
        'Generated by `make bench` (`' + ' '.join(['python -m benchmarks.run', *argv])
        + '`'
        f'{", quick mode" if quick else ""}) on {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}'
        f' at commit {git_commit()}; the whole suite took {elapsed:.0f} s. Do not edit by hand: '
        'rerun `make bench`. Every figure is the median and the 99th percentile over repeated '
        'samples, each beside a baseline measured in the same run on the same machine.',
        '',
        '## Machine',
        '',
        '| | |',
        '|---|---|',
    ]
    lines += [f'| {k} | {v} |' for k, v in mach.items()]
    lines += ['', '## Figures', '', table(rows), '']
    for fig, res in details:
        lines += [f'## {fig.title}', '', res.details.strip(), '']
    if extra:
        lines += [extra.strip(), '']
    return '\n'.join(lines)


__all__ = ['Context', 'Row', 'Result', 'Figure', 'REGISTRY', 'figure', 'median_p99',
           'time_calls', 'time_runs', 'profile_text', 'machine', 'markdown', 'table',
           'text_table', 'fmt']


def run_figures(names, quick: bool, prefix: str):
    """Run the registered figures named in `names` as `make bench` does, printing each;
    returns (rows, [(figure, result)], seconds, machine) for a splice into BENCHMARKS.md."""
    import tempfile
    figs = [f for f in REGISTRY if f.name in names]
    rows, details = [], []
    t0 = time.perf_counter()
    mach = machine()
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        for f in figs:
            print(f'\n== {f.name}: {f.title}', flush=True)
            t = time.perf_counter()
            res = f.fn(Context(quick=quick, tmpdir=tempfile.mkdtemp(dir=tmp)))
            rows += res.rows
            details.append((f, res))
            print(text_table(res.rows))
            print(f'   ({time.perf_counter() - t:.0f} s)', flush=True)
    return rows, details, time.perf_counter() - t0, mach


def regenerated_note(what: str, command: str, quick: bool, seconds: float, mach: dict) -> str:
    """The italic line a spliced section carries: what was regenerated, by which command."""
    return (f'*{what} regenerated by `python -m {command}{" --quick" if quick else ""}` on '
            f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())} at commit {git_commit()} '
            f'({seconds:.0f} s; the machine as above, load average at start '
            f'{mach["load average at start"]}); `make bench` runs them with the rest.*')


def update_benchmarks(path, names, quick: bool, *, splice, what: str, command: str) -> int:
    """Run the figures `names` and `splice(text, rows, details, note=...)` them into the
    BENCHMARKS.md at `path` in place (the 'update' commands of the figure modules)."""
    from pathlib import Path
    rows, details, seconds, mach = run_figures(names, quick, 'tvsl-update-')
    note = regenerated_note(what, command, quick, seconds, mach)
    p = Path(path)
    p.write_text(splice(p.read_text(), rows, details, note=note))
    print(f'\nupdated {p}')
    return 0
