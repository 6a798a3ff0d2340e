"""Rows of the itae_report figure for a bag as ``ros2 bag record -s mcap`` writes it: zstd chunks.

The bag is generated here with the mcap library's own writer (``bagfile.write_pipeline_bag``
with ``container='zstd'``: ``mcap.writer.Writer``, zstd, 768 KiB chunks as rosbag2's default
``mcap::McapWriterOptions``, message indexes, summary, rosbag2's metadata.yaml), holding the
same messages as the uncompressed pipeline bag of the figure. Measured, alternating, as child
processes: `itae_report` on it (chunks decompressed in the walk's own thread,
tvsl_control.bag.inflate) and `itae_report` on the uncompressed bag (the baseline: what the
reader does without decompressing).
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from .bagfile import bag_size, write_pipeline_bag
from .harness import Row, median_p99


def _report(path: str) -> dict:
    with open(path) as fh:
        return json.load(fh)


def compare_reports(a, b) -> tuple[float, int]:
    """(largest relative difference of two reports' floats, number of other leaves that
    differ): the windows of two containers cut the sums (ITAE, chattering) at other
    messages, so those agree to rounding; everything else must be equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return 0.0, 1
        parts = [compare_reports(a[k], b[k]) for k in a]
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return 0.0, 1
        parts = [compare_reports(x, y) for x, y in zip(a, b)]
    elif isinstance(a, float) and isinstance(b, float):
        if a == b:
            return 0.0, 0
        return abs(a - b) / max(abs(a), abs(b)), 0
    else:
        return 0.0, int(a != b)
    return max((p[0] for p in parts), default=0.0), sum(p[1] for p in parts)


def zstd_rows(ctx, duration: float, plain_bag: str, run_child, repeat: int = 3):
    """(rows, details) for the zstd bag of `duration` [s] beside `plain_bag` (the same
    messages, uncompressed chunks)."""
    label = f'{duration / 3600:g} h bag' if duration >= 3600 else f'{duration / 60:g} min bag'
    full = duration >= 3600
    bagdir = os.path.join(ctx.tmpdir, 'zstd_bag')
    t0 = time.perf_counter()
    n_msgs = write_pipeline_bag(bagdir, duration=duration, container='zstd')
    gen = time.perf_counter() - t0
    size = bag_size(bagdir) / 1e6
    ctx.log(f'  zstd bag (mcap writer): {n_msgs} messages, {size:.0f} MB, generated in '
            f'{gen:.0f} s')
    kinds = ('zstd', 'plain')
    out = {k: os.path.join(ctx.tmpdir, f'{k}.json') for k in kinds}
    cli = ['-m', 'tvsl_control.cli.itae_report']
    runs = {k: [] for k in kinds}
    for _ in range(repeat):        # alternating, so that load drifts hit both alike
        runs['zstd'].append(run_child([*cli, bagdir, '--json', out['zstd'], '--overwrite']))
        runs['plain'].append(run_child([*cli, plain_bag, '--json', out['plain'],
                                        '--overwrite']))
    reports = {k: _report(v) for k, v in out.items()}
    rel, other = compare_reports(reports['zstd'], reports['plain'])
    # a sum of N terms in another order: rounding ~1e-16 x sqrt(N) relative, N = 3.6 M
    same = rel <= 1e-12 and other == 0
    profile = json.loads(run_child(['-m', 'benchmarks.bag_figures', 'streamed',
                                    bagdir])['stdout'])
    wall = {k: np.array([r['wall'] for r in v]) for k, v in runs.items()}
    rss = {k: np.array([r['maxrss_mb'] for r in v]) for k, v in runs.items()}
    cpu = {k: np.array([r['user'] + r['sys'] for r in v]) for k, v in runs.items()}
    med = {k: median_p99(v) for k, v in wall.items()}
    ratio = wall['zstd'] / wall['plain']            # per pair, taken in turn
    tail = '' if full else ' (for 1 h)'
    rows = [
        Row('itae_report', f'zstd bag of the mcap writer (rosbag2 default chunks; {label}, '
            f'{n_msgs / 1e6:.1f} M msgs): whole CLI, child process', *med['zstd'], 's',
            'the same messages in uncompressed chunks (BagWriter)', *med['plain'],
            '<= 8 s' + tail, med['zstd'][0] <= 8.0 if full else None, samples=repeat),
        Row('itae_report', 'zstd / uncompressed wall time, per pair of runs taken in turn',
            *median_p99(ratio), '', '-', None, None, '<= 1.5' + tail,
            float(np.median(ratio)) <= 1.5 if full else None, samples=repeat),
        Row('itae_report', f'peak RSS of that process (zstd, {label}; sampled every 10 ms)',
            *median_p99(rss['zstd']), 'MB', 'uncompressed chunks', *median_p99(rss['plain']),
            '< 512 MB' + tail, float(np.max(rss['zstd'])) < 512 if full else None,
            samples=repeat),
        Row('itae_report', 'CPU time (user + system) of the zstd run', *median_p99(cpu['zstd']),
            's', 'uncompressed chunks', *median_p99(cpu['plain']), '-', None, samples=repeat),
        Row('itae_report', 'zstd report vs the uncompressed one: largest relative '
            'difference (sums; every other number equal)', rel, rel, '', '-', None, None,
            '<= 1e-12', same, samples=1, note=f'{other} other numbers differ'),
    ]
    details = f"""
The zstd bag: the same {n_msgs / 1e6:.1f} M messages written by the mcap library's own writer
(`mcap.writer.Writer`, `CompressionType.ZSTD`, chunk size 768 KiB: `mcap::McapWriterOptions`'
DefaultChunkSize, which `ros2 bag record -s mcap` uses; message indexes and summary; rosbag2's
metadata.yaml beside it), {size:.0f} MB, {gen:.0f} s to generate (not timed). The Python writer
compresses at zstandard's default level 3 where the C++ writer's CompressionLevel::Default is
level 1: the file is a little smaller, decompression runs at the same speed. `itae_report`
ran {repeat} times on it and on the uncompressed bag, alternating (medians: {med['zstd'][0]:.2f} s,
{med['plain'][0]:.2f} s, ratio per pair {np.median(ratio):.2f}; CPU
{np.median(cpu['zstd']):.2f} s, {np.median(cpu['plain']):.2f} s; peak RSS
{np.median(rss['zstd']):.0f}, {np.median(rss['plain']):.0f} MB). The reports agree:
sums (ITAE, chattering) to a relative {rel:.1g} (the windows are whole chunks, and the two
writers cut chunks at other messages, so the sums are added in another order), {other} other
numbers differ.

The reader (bag/inflate.py, bag/mcap_file.py): each chunk is decompressed when the walk
reaches it (zstandard's `stream_reader(...).readinto`: one decompressor object, straight to
its place in a segment, a reused 16 MB buffer of consecutive chunks) and its CRC checked; a
window of the reader reads its chunks in their segment, without a copy (first touches of
fresh memory are slow on this machine, see above, hence the reuse). A read-ahead thread and
a walk in a forked child process were measured and removed (BENCHMARKS.md, "Speed
mechanisms").

Profile of the streamed report on the zstd bag ({profile['wall']:.1f} s under cProfile;
tottime):

```
{profile['profile']}
```
"""
    return rows, details


__all__ = ['zstd_rows']
