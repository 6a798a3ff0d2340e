"""Figures through DDS: the node pipeline as separate processes on this machine's loopback.

The figures live in dds_lockstep (lockstep, its probes and floor), dds_realtime (1 kHz and the
bare sleep loop) and dds_recorder (5 kHz into the recorder), on dds_common's process helpers;
this module is their command line and their splice into BENCHMARKS.md.

Every run starts its own processes (``python -m tvsl_control.nodes.*``) with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own, and measures what the
nodes themselves report (arm_sim's summary line and its TVSL_TIMING_FILE, the recorder's
counts and its bag). "Lean" is the nodes as shipped with TVSL_DDS_PROFILE=loopback
(tvsl_control/nodes/executor.py and codecs.py: the lean spin loop, the CDR codecs; the
package's Fast DDS profile); "default" is the same nodes with
``TVSL_EXECUTOR=default TVSL_DDS_PROFILE=system``: rclpy's SingleThreadedExecutor and message
conversion and Fast DDS's defaults, i.e. the nodes before that change. Lean and default runs
alternate, so both see the same machine.

Worker modes (used by the figures, usable by hand)::

    python -m benchmarks.dds_figures lockstep [--recorder] [--default] [--duration S]
    python -m benchmarks.dds_figures realtime [--rate HZ] [--default] [--duration S]
    python -m benchmarks.dds_figures recorder [--rate HZ] [--default] [--count N]
    python -m benchmarks.dds_figures publish RATE COUNT   # the 5 kHz source
    python -m benchmarks.dds_figures wall [--layout processes|composed] [--wall S]
    python -m benchmarks.dds_figures nodework | wakecost | pubcost reader|writer
    python -m benchmarks.dds_figures pingpong echo|ping|both   # the two-hop floor
    python -m benchmarks.dds_figures update [--quick]     # only these figures, spliced
                                                                  # into BENCHMARKS.md
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from .dds_common import PINNED, REPO
from .dds_lockstep import (_node_work, _pingpong, _publish_cost, run_lockstep, run_wall,
                           wake_cost)
from .dds_realtime import _pct, run_realtime
from .dds_recorder import _publish, run_recorder


# ================================================================ BENCHMARKS.md

DDS_FIGURES = ('dds_lockstep', 'dds_realtime', 'dds_recorder')


def splice(text: str, rows: list, details: list, *, note: str) -> str:
    """BENCHMARKS.md with this module's rows and sections replaced (or added): the rows at the
    end of the figures table, the sections before "Changes made for speed"; the rest as it was."""
    from .harness import table
    lines = text.splitlines()
    head = '| figure | measured |'
    try:
        t0 = next(i for i, ln in enumerate(lines) if ln.startswith(head))
    except StopIteration:
        raise ValueError('no figures table in BENCHMARKS.md') from None
    t1 = t0
    while t1 < len(lines) and lines[t1].startswith('|'):
        t1 += 1
    mine = {r.figure for r in rows}
    kept = [ln for ln in lines[t0 + 2:t1] if ln.split('|')[1].strip() not in mine]
    new_rows = table(rows).splitlines()[2:]
    lines[t0 + 2:t1] = kept + new_rows
    titles = {f'## {fig.title}' for fig, _ in details}
    out, skip = [], False
    for ln in lines:
        if ln.startswith('## '):
            skip = ln in titles
        if not skip:
            out.append(ln)
    sections = []
    for i, (fig, res) in enumerate(details):
        sections += [f'## {fig.title}', '']
        if i == 0:
            sections += [note, '']
        sections += [res.details.strip(), '']
    at = next((i for i, ln in enumerate(out) if ln.startswith('## Changes made for speed')),
              len(out))
    out[at:at] = sections
    return '\n'.join(out).rstrip('\n') + '\n'


def update(path: Path, quick: bool) -> int:
    """Run this module's figures (the harness's way) and splice them into `path`."""
    from .harness import update_benchmarks
    return update_benchmarks(path, DDS_FIGURES, quick, splice=splice,
                             what='These DDS sections and their rows were',
                             command='benchmarks.dds_figures update')


# ================================================================ CLI

def _main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='dds_figures')
    sub = ap.add_subparsers(dest='mode', required=True)
    a = sub.add_parser('lockstep')
    a.add_argument('--recorder', action='store_true')
    a.add_argument('--default', action='store_true', help='rclpy executor, no tuning')
    a.add_argument('--duration', type=float, default=6.0)
    a.add_argument('--repeat', type=int, default=1)
    a.add_argument('--pin', action='store_true', help='arm_sim + controller on CPU 0, '
                   'recorder on CPU 1')
    b = sub.add_parser('realtime')
    b.add_argument('--rate', type=float, default=1000.0)
    b.add_argument('--default', action='store_true')
    b.add_argument('--duration', type=float, default=10.0)
    b.add_argument('--pin', action='store_true', help='both on CPU 0')
    c = sub.add_parser('recorder')
    c.add_argument('--rate', type=float, default=5000.0)
    c.add_argument('--default', action='store_true')
    c.add_argument('--count', type=int, default=10000)
    d = sub.add_parser('publish')
    d.add_argument('rate', type=float)
    d.add_argument('count', type=int)
    d.add_argument('--wait-log')
    sub.add_parser('nodework')
    e = sub.add_parser('pubcost')
    e.add_argument('role', choices=('reader', 'writer'))
    sub.add_parser('wakecost')
    g = sub.add_parser('pingpong', help='the two-hop floor (worker)')
    g.add_argument('role', choices=('echo', 'ping', 'both'))
    g.add_argument('--rounds', type=int, default=3000)
    w = sub.add_parser('wall', help='lockstep for a wall-clock budget, start-up included')
    w.add_argument('--layout', choices=('processes', 'composed'), default='processes')
    w.add_argument('--wall', type=float, default=30.0)
    w.add_argument('--pin', action='store_true')
    u = sub.add_parser('update', help='run the DDS figures, splice them into BENCHMARKS.md')
    u.add_argument('--quick', action='store_true')
    u.add_argument('--output', default=str(REPO / 'BENCHMARKS.md'))
    args = ap.parse_args(argv)
    if args.mode == 'update':
        return update(Path(args.output), args.quick)
    if args.mode == 'publish':
        return _publish(args.rate, args.count, args.wait_log)
    if args.mode == 'nodework':
        print(json.dumps(_node_work()), flush=True)
        return 0
    if args.mode == 'pubcost':
        print(json.dumps(_publish_cost(args.role)), flush=True)
        return 0
    if args.mode == 'pingpong':
        print(json.dumps(_pingpong(args.role, args.rounds)), flush=True)
        return 0
    if args.mode == 'wakecost':
        print(json.dumps(wake_cost()))
        return 0
    work = Path(tempfile.mkdtemp(prefix='tvsl-dds-'))
    print(f'work directory {work}', file=sys.stderr)
    if args.mode == 'lockstep':
        for i in range(args.repeat):
            r = run_lockstep(work / f'run{i}', lean=not args.default, recorder=args.recorder,
                             duration=args.duration, cpus=PINNED if args.pin else None)
            print(json.dumps(r))
    elif args.mode == 'wall':
        r = run_wall(work, layout=args.layout, wall=args.wall,
                     cpus=PINNED if args.pin else None)
        print(json.dumps(r))
    elif args.mode == 'realtime':
        r = run_realtime(work, lean=not args.default, rate=args.rate, duration=args.duration,
                         cpus=PINNED if args.pin else None)
        lat = r.pop('latency_s') * 1e6
        r['latency_us'] = {'p50': float(np.median(lat)), 'p99': float(np.percentile(lat, 99)),
                           'max': float(lat.max())}
        r['late_pct'] = _pct(r)
        print(json.dumps(r))
    elif args.mode == 'recorder':
        print(json.dumps(run_recorder(work, lean=not args.default, rate=args.rate,
                                      count=args.count)))
    return 0


if __name__ == '__main__':
    sys.exit(_main())