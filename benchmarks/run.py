"""bench: the benchmark suite (``make bench``; not part of ``make test``).

    python -m benchmarks.run [--quick] [--only NAME[,NAME]] [--list] [--output FILE]

Runs every registered figure (benchmarks/), prints the table and, for a full run of
every figure, writes BENCHMARKS.md at the repository root with the machine described.
``--quick`` (< 2 min) and ``--only`` print only, unless ``--output`` names a file.
"""
from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

from . import FIGURE_MODULES
from . import harness


# What was changed for speed, with the numbers before (measured with this suite's methods on
# the same machine before the change; the numbers after are the figures above).
def changes() -> str:
    """The 'Changes made for speed' section: the core rows from core_figures (their before
    figures live there), the others here."""
    from . import core_figures as cf
    fmt = cf.change_values()
    rows = [cf.CHANGE_ROWS[k].format(**fmt) for k in cf.CHANGE_ROWS] + list(OTHER_CHANGES)
    return ('\n## Changes made for speed\n\n| change | files | before | after |\n'
            '|---|---|---|---|\n' + '\n'.join(rows) + '\n' + speed_mechanisms())


#: What each speed mechanism bought against its simplest alternative, kept or removed (issue
#: 26): measured by hand in paired runs, kept as Markdown beside the docs.
SPEED_MECHANISMS = Path(__file__).resolve().parents[1] / 'docs' / 'speed_mechanisms.md'


def speed_mechanisms() -> str:
    """The 'Speed mechanisms' section (docs/speed_mechanisms.md), '' if it is not there."""
    try:
        return SPEED_MECHANISMS.read_text()
    except OSError:
        return ''


OTHER_CHANGES = (
    '| a different design for many runs: the vectorised batch simulator (closed-form dynamics '
    'over a batch axis, the hybrid stick/slip rule vectorised, friction events as '
    'sub-batches) | core/sim/batch.py (new), closed_form.py (C dq + G written out) | 1000 runs: '
    'the single-run loop, ~220 s (DLSMC) | batch rows |',
    '| bag reader: one gather pass per batch for the layout check and all fields, one for the '
    'record headers; mapped pages dropped from the resident set behind the reader '
    '(`MADV_DONTNEED`); no unused per-message copy | bag/reader.py | 1-hour bag: 16.8 s, '
    '5.1 GB peak RSS; each JointState topic 2.1-2.3 s | 13.4 s, 2.7 GB (the next row\'s '
    'before) |',
    '| a different design for the report: streamed over the bag in windows of whole chunks '
    '(`iter_windows`), states and reference joined as they become final, the metrics as '
    'running sums and maxima (`MetricsAccumulator`; `evaluate` is it with one piece); '
    '`--plot` keeps the whole run | bag/reader.py, report.py, core/sim/metrics.py, '
    'cli/itae_report.py | 1-hour bag: 13.4 s, 2.7 GB peak RSS (the whole-bag path, measured '
    'again beside it) | itae_report rows |',
    '| zstd chunks (`ros2 bag record -s mcap`): decompressed and CRC-checked 8 chunks ahead '
    'in a background thread (zstandard `readinto`, one decompressor, pooled buffers; C with '
    'the GIL released), the window arena reused, message-index positions merged by a stable '
    'sort; the reader split into mcap_file (walk), inflate (chunks), reader (columns) | '
    'bag/mcap_file.py, bag/inflate.py (new), bag/reader.py | 1-hour zstd bag: 10.7 s, 259 MB '
    '(issue 13); on a shared machine, main-thread CPU of the streamed report 20.9 s before, '
    '13.0 s after | itae_report zstd rows |',
    '| `--plot`: fixed figure margins instead of `tight_layout`, motion starts as one '
    '`vlines` per axis instead of an `axvline` each | plots.py | plot_series on 21-motion '
    'envelopes 7.2 s CPU | 4.3 s CPU (alternating, same process) |',
    '| bag walk: each chunk\'s message headers (position, length, channel, log time) gathered '
    'once, from its message indexes, instead of an opcode and a length gather in the walk and '
    'a header gather again per window; the report the same byte for byte | bag/mcap_file.py '
    '| 1-hour zstd bag: 7.30 s (farm-bench, 5 pairs, median ratio 0.90); walk alone of the '
    'uncompressed bag 2.83 s -> 1.80 s (Intel Xeon host, session 10) | itae_report rows |',
    '| zstd chunks decompressed straight into segments that windows read in place (a pool of '
    'three 16 MB buffers of consecutive chunks; a window ends where its segment does) instead '
    'of into small pool buffers copied into a window arena by the main thread | '
    'bag/inflate.py, bag/mcap_file.py | 1-hour zstd bag: 7.01 s (farm-bench, 5 pairs, median '
    'ratio 0.89), the main thread\'s copy 0.70 s of it; the report\'s sums within 6.6e-16 '
    '(relative; windows cut elsewhere), every other number equal | itae_report rows |',
    '| a different design for the report\'s reader: the record walk in a child process '
    '(forked; its inflater decompresses into shared segments, each window\'s message headers '
    'go into shared memory, a few numbers through a pipe; the child keeps to one CPU) while '
    'the report\'s process decodes in place and joins; windows of the joined topics only | '
    'bag/walker.py (new), bag/inflate.py, bag/mcap_file.py, bag/reader.py, join.py | 1-hour '
    'zstd bag: 7.68 s (a2c6bc0), against 4.83 s (farm-bench, 5 pairs, median ratio 0.64, '
    'spread 0.60-0.73); the walk in the report\'s process, same code: ratio 0.87 before the '
    'shared headers and the pinning; the report the same bit for bit either way | itae_report '
    'rows (the "before" row: bag_figures one_process) |',
    '| CDR layout check: only the words from the first to the last checked byte compared; '
    'each field copied once from the gathered block, not through a contiguous temporary | '
    'wire/cdr.py | decode of 12 windows of the 1-hour zstd bag (1.6 M messages), in-process, '
    '7 alternations: 0.249 s, 0.220 s after, the columns equal bit for bit; whole zstd report '
    'ratio 0.974 (4 pairs) | itae_report rows |',
    '| the bag writer packs its MCAP records itself (bag/mcap_writer.py) instead of through '
    'the mcap library\'s Writer, whose per-message record objects cost several us | '
    'bag/mcap_writer.py (new), bag/writer.py | `BagWriter.write` 5.5 us per message, 2.1 us '
    'after (500 k messages, same run); composed lockstep: the recorder\'s writer thread held '
    'the GIL 6.8 % of the time, 1.6 % after (py-spy --gil, 12 s each, one pair) | DDS lockstep '
    'and recorder rows |',
)


def _load() -> list:
    for mod in FIGURE_MODULES:
        importlib.import_module(mod)
    return harness.REGISTRY


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog='bench', description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='fewer repetitions, smaller bag (< 2 min)')
    ap.add_argument('--only', metavar='NAME', help='comma-separated figure names (see --list)')
    ap.add_argument('--list', action='store_true', help='list the figures and exit')
    ap.add_argument('--output', metavar='FILE', help='write the markdown report here '
                    '(default: BENCHMARKS.md for a full run, nothing otherwise)')
    ap.add_argument('--keep-tmp', action='store_true', help='keep the generated bags and runs')
    args = ap.parse_args(argv)
    figures = _load()
    if args.list:
        for f in figures:
            print(f'{f.name:<16} {f.title}')
        return 0
    if args.only:
        wanted = [w.strip() for w in args.only.split(',') if w.strip()]
        unknown = set(wanted) - {f.name for f in figures}
        if unknown:
            print(f'bench: unknown figure(s) {sorted(unknown)}; --list shows them',
                  file=sys.stderr)
            return 2
        figures = [f for f in figures if f.name in wanted]
    output = args.output
    if output is None and not args.quick and not args.only:
        output = str(Path(__file__).resolve().parents[1] / 'BENCHMARKS.md')
    mach = harness.machine()
    print('machine: ' + '; '.join(f'{k}: {v}' for k, v in mach.items()))
    tmp = tempfile.mkdtemp(prefix='tvsl-bench-')
    rows, details, failed = [], [], []
    t_start = time.perf_counter()
    try:
        for f in figures:
            print(f'\n== {f.name}: {f.title}' + (f' ({f.quick_note})' if args.quick and
                                                 f.quick_note else ''), flush=True)
            t0 = time.perf_counter()
            ctx = harness.Context(quick=args.quick, tmpdir=tempfile.mkdtemp(dir=tmp))
            try:
                res = f.fn(ctx)
            except Exception:
                traceback.print_exc()
                failed.append(f.name)
                continue
            rows += res.rows
            details.append((f, res))
            print(harness.text_table(res.rows))
            print(f'   ({time.perf_counter() - t0:.0f} s)', flush=True)
    finally:
        if args.keep_tmp:
            print(f'kept {tmp}')
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    elapsed = time.perf_counter() - t_start
    print('\n' + harness.table(rows))
    if output:
        text = harness.markdown(rows, details, mach=mach, argv=argv, elapsed=elapsed,
                                quick=args.quick, extra=changes() if not args.only else '')
        Path(output).write_text(text + '\n')
        print(f'\nwrote {output}')
    if failed:
        print(f'bench: figure(s) failed: {", ".join(failed)}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
