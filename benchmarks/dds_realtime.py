"""The real-time figure: arm_sim at 1 kHz and 500 Hz with smc_controller through DDS, late
commands and state-to-command latency, beside the machine's bare sleep loop."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .dds_common import (CONTROLLER_READY, PAPER000, REPO, Proc, _load, _node,
                         _wait_for_text, domain_id, node_env, sim_summary)
from .harness import Result, Row, figure

#: what a node logs of its scheduling (nodes/scheduling.py, Applied.line)
_SCHED_LINE = re.compile(r'scheduling: (SCHED_FIFO \d+ on \d+ threads|the ordinary scheduler), '
                         r'memory (?:locked|not locked)')
_LATENCY_LINE = re.compile(r'CPU wake-up latency held to (\d+) us')


def run_realtime(workdir: Path, *, lean: bool, rate: float, duration: float,
                 law: str = 'tvsl', cpus: dict | None = None, composed: bool = False,
                 priority: int = 0, dma_latency: int = -1) -> dict:
    """arm_sim in real time at `rate` Hz and smc_controller, `duration` s: late commands and
    the state-to-command latency measured inside arm_sim (TVSL_TIMING_FILE). The controller's
    state_timeout is 1000 periods: a stall of the machine must not turn the latency run into a
    fault-handling run (zero torque, a new motion). `composed`: the two nodes in one process
    (nodes/compose.py ``--no-recorder``) instead of two. `priority` > 0: both nodes with
    ``thread_priority`` at it and ``lock_memory: true`` (sleeping real-time loops; each child
    bounded by ``timeout``); ``out['scheduling']`` is what the nodes logged they got.
    `dma_latency` >= 0: the controller asks ``cpu_dma_latency`` at it (machine-wide: both nodes
    run under it)."""
    workdir.mkdir(parents=True, exist_ok=True)
    timing = workdir / 'timing.npz'
    env = node_env(domain_id(), lean)
    cpus = cpus or {}
    T = 1.0 / rate
    sim_p = [f'sample_time:={T!r}', 'lockstep:=false', 'publish_clock:=false',
             f'duration:={duration}']
    ctl_p = [f'sample_time:={T!r}', f'law:={law}', 'use_sim_time:=false', 'state_timeout:=1000']
    if priority:
        sim_p += [f'thread_priority:={priority}', 'lock_memory:=true']
        ctl_p += [f'thread_priority:={priority}', 'lock_memory:=true']
    if dma_latency >= 0:
        ctl_p += [f'cpu_dma_latency:={dma_latency}']
    limit = 120.0 + 3 * duration if priority else None
    procs = {}
    try:
        if composed:
            args = ['-m', 'tvsl_control.nodes.compose', '--no-recorder']
            for role, pairs in (('sim', sim_p), ('controller', ctl_p)):
                args += [a for pair in pairs for a in (f'--{role}', pair)]
            procs['sim'] = Proc([*args, '--ros-args', '--params-file', str(PAPER000)],
                                {**env, 'TVSL_TIMING_FILE': str(timing)},
                                workdir / 'composed.log', cpus.get('sim'), limit)
        else:
            common = ['--params-file', str(PAPER000)]
            procs['controller'] = _node('smc_controller', *common,
                                        *[a for pair in ctl_p for a in ('-p', pair)], env=env,
                                        log=workdir / 'controller.log',
                                        cpus=cpus.get('controller'), limit=limit)
            _wait_for_text(procs['controller'], [CONTROLLER_READY], 60.0,
                           'the controller did not start')
            procs['sim'] = _node('arm_sim', *common, *[a for pair in sim_p for a in ('-p', pair)],
                                 env={**env, 'TVSL_TIMING_FILE': str(timing)},
                                 log=workdir / 'sim.log', cpus=cpus.get('sim'), limit=limit)
        rc = procs['sim'].wait(120.0 + 3 * duration)
        sim_text = procs['sim'].text()
        if rc != 0:
            raise RuntimeError(f'arm_sim exited with {rc}:\n{sim_text[-2000:]}')
    finally:
        for name in ('controller', 'sim'):
            if name in procs:
                procs[name].stop()
    out = sim_summary(sim_text)
    out.update(latency_from_timing(timing, T))
    texts = [sim_text] + ([procs['controller'].text()] if 'controller' in procs else [])
    out['scheduling'] = sorted({m.group(1) for t in texts for m in _SCHED_LINE.finditer(t)})
    out['latency_held'] = sorted({int(m.group(1)) for t in texts
                                  for m in _LATENCY_LINE.finditer(t)})
    out['cpu'] = {k: p.cpu for k, p in procs.items()}
    return out


def latency_from_timing(path: Path, T: float) -> dict:
    """State-to-command latency: for each state published after the first command arrived,
    the time from its publication to the first command received after it; late = that command
    came after the next state was published (the step from it ran on an older command)."""
    with np.load(path) as z:
        pub = z['published_ns'].astype(np.int64)
        rcv = z['received_ns'].astype(np.int64)
    if len(rcv) == 0:
        raise RuntimeError('arm_sim received no command')
    pub = pub[pub > rcv[0]]
    j = np.searchsorted(rcv, pub[:-1], side='left')
    ok = j < len(rcv)
    lat = (rcv[j[ok]] - pub[:-1][ok]) * 1e-9
    late = rcv[j[ok]] > pub[1:][ok]
    # what the late ones are: a state published late by arm_sim's own thread (the next one
    # came on schedule, less than 3/4 of a period after it) or an answer slower than a period;
    # and how they come (runs of consecutive late states)
    gap = ((pub[1:] - pub[:-1])[ok]) * 1e-9
    edges = np.diff(np.concatenate([[0], late.astype(np.int8), [0]]))
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    return {'latency_s': lat, 'late_by_timing': int(late.sum()), 'answered_states': int(ok.sum()),
            'states_after_first_command': int(len(pub)),
            'late_sim_woke_late': int(np.sum(late & (gap < 0.75 * T))),
            'late_runs': int(len(runs)), 'late_longest_run': int(runs.max()) if len(runs) else 0}



def sleep_jitter(duration: float = 20.0, period: float = 1e-3) -> dict:
    """A plain Python loop (no ROS) sleeping to absolute deadlines every `period` with ~0.1 ms
    of work each, timer slack 1 us as the lean nodes have it: how late it wakes [us] -- the
    floor under any real-time figure on this machine."""
    from tvsl_control.nodes.executor import fine_timer_slack
    fine_timer_slack()
    n = int(duration / period)
    late = np.empty(n)
    start = time.monotonic()
    for j in range(1, n + 1):
        deadline = start + j * period
        d = deadline - time.monotonic()
        if d > 0:
            time.sleep(d)
        late[j - 1] = time.monotonic() - deadline
        x = 0
        for _ in range(2000):
            x += 1
    late *= 1e6
    return {'p50': float(np.median(late)), 'p99': float(np.percentile(late, 99)),
            'max': float(late.max()), 'over_1ms': int(np.sum(late > 1000)), 'n': n}



def _pct(r: dict) -> float:
    return 100.0 * r['stale'] / max(r['states_after_first_command'], 1)


#: the SCHED_FIFO priority of the scheduled runs: ros2_control_node's (config/hardware.yaml)
RT_PRIORITY = 50
#: (layout, rate, thread_priority, busy loops beside, cpu_dma_latency): the cells of one run of
#: the figure (cpu_dma_latency 0 only where it can matter: alone, CPUs idle between periods)
REALTIME_KINDS = tuple((layout, 1000.0, prio, busy, -1) for prio in (0, RT_PRIORITY)
                       for busy in (False, True) for layout in ('lean', 'composed')) + tuple(
    (layout, 1000.0, RT_PRIORITY, False, 0) for layout in ('lean', 'composed')) + (
    ('lean', 500.0, 0, False, -1), ('default', 1000.0, 0, False, -1))
BUSY_CODE = 'while True: pass'


def _ordinary_and_orphan_safe() -> None:
    """In a busy loop's child before exec: the ordinary scheduler whatever this process runs
    at (a busy loop at SCHED_FIFO would take its CPU whole: RT throttling is off here), and
    SIGKILL when this process dies."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    import ctypes
    ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG


class BusyLoops:
    """`n` ``python3 -c "while True: pass"`` beside a run, at the ordinary scheduler, killed
    on exit (and with this process)."""

    def __init__(self, n: int = 2):
        self.n, self.procs = n, []

    def __enter__(self):
        for _ in range(self.n):
            self.procs.append(subprocess.Popen(['python3', '-c', BUSY_CODE],
                                               preexec_fn=_ordinary_and_orphan_safe,
                                               stdout=subprocess.DEVNULL,
                                               stderr=subprocess.DEVNULL))
        time.sleep(0.5)  # both running before the run starts
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait(10.0)
        self.procs = []
        return False


def sleep_jitter_at(priority: int, duration: float) -> dict:
    """:func:`sleep_jitter` in a child process at SCHED_FIFO `priority` (0: the ordinary
    scheduler) -- a sleeping loop, bounded by ``timeout``."""
    code = ('import json, os, sys\n'
            'from benchmarks.dds_realtime import sleep_jitter\n'
            'p = int(sys.argv[1])\n'
            'if p:\n'
            '    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p))\n'
            'print(json.dumps(sleep_jitter(float(sys.argv[2]))))\n')
    limit = 3 * duration + 30
    env = {**os.environ, 'PYTHONPATH': str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', '')}
    r = subprocess.run(['timeout', '-k', '5', f'{limit:.0f}', sys.executable, '-c', code,
                        str(priority), str(duration)], capture_output=True, text=True, env=env,
                       timeout=limit + 10, cwd=REPO)
    if r.returncode != 0:
        raise RuntimeError(f'sleep loop at priority {priority}: rc {r.returncode}: '
                           f'{r.stderr[-1000:]}')
    return json.loads(r.stdout.strip().splitlines()[-1])


def _steal() -> tuple:
    """(steal, total) jiffies of all CPUs (/proc/stat): the hypervisor's share."""
    with open('/proc/stat') as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return v[7], sum(v[:8])


def _cell(kind) -> str:
    layout, rate, prio, busy, dma = kind
    return (f'{layout} {rate:.0f} Hz, {"FIFO %d + lock_memory" % prio if prio else "ordinary"}'
            f'{", cpu_dma_latency %d" % dma if dma >= 0 else ""}'
            f'{", 2 busy loops" if busy else ""}')


def _verdict(late, lat, two, one) -> str:
    """The target's sentence for the two layouts' loaded FIFO cells."""
    def met(rs):
        return late(rs)[0] <= 0.5 and lat(rs)[1] < 500.0
    says = {(True, True): 'met by both layouts in this run.',
            (False, True): 'met by the composed layout in this run, missed by 2 processes '
                           '(the rows above): on 2 vCPUs shared with other jobs the five-thread '
                           'round trip is the limit; a core reserved for the loop (isolcpus) '
                           'is what would remove it.',
            (True, False): 'met by 2 processes in this run, missed by the composed layout.',
            (False, False): 'missed by both layouts in this run (the rows above): on 2 vCPUs '
                            'shared with other jobs the round trip is the limit; a core '
                            'reserved for the loop (isolcpus) is what would remove it.'}
    return says[(met(two), met(one))] + (f' (2 processes: {late(two)[0]:.3f} %, p99 '
                                         f'{lat(two)[1]:.0f} us; composed: {late(one)[0]:.3f} '
                                         f'%, p99 {lat(one)[1]:.0f} us.)')


def _idle_sentence(alone: float, busy: float, prio: int) -> str:
    """What this run says of FIFO alone against FIFO beside the busy loops (2 processes)."""
    if alone > busy:
        return (f'at FIFO {prio} the two processes did worse alone ({alone:.3f} %) than '
                f'beside the two busy loops ({busy:.3f} %) in this run.')
    return (f'at FIFO {prio} the two processes alone ({alone:.3f} %) did not do worse than '
            f'beside the two busy loops ({busy:.3f} %) in this run.')


@figure('dds_realtime', title='Real time through DDS: 1 kHz vs 500 Hz, priority and load',
        order=71, quick_note='quick mode: 10 s runs, 1 of each')
def realtime_figure(ctx) -> Result:
    repeat = 1 if ctx.quick else 3
    duration = 10.0 if ctx.quick else 30.0
    tmp = Path(ctx.tmpdir)
    runs = {k: [] for k in REALTIME_KINDS}
    failed = []
    load0 = _load()
    for i in range(repeat):
        for kind in REALTIME_KINDS:
            layout, rate, prio, busy, dma = kind
            if layout == 'default' and i > 0:
                continue  # the "before" once per suite run: it is far from the target
            for attempt in range(3):
                s0 = _steal()
                try:
                    with BusyLoops(2 if busy else 0):
                        r = run_realtime(tmp / f'rt_{layout}_{rate:.0f}_{prio}_{busy:d}_{dma}_'
                                         f'{i}_{attempt}', lean=layout != 'default', rate=rate,
                                         duration=duration, composed=layout == 'composed',
                                         priority=prio, dma_latency=dma)
                    break
                except RuntimeError as exc:  # arm_sim stopped (diverged): noted, run again
                    text = str(exc).splitlines()
                    why = next((ln for ln in text if 'ERROR' in ln or 'diverged' in ln),
                               text[-1] if text else '')
                    failed.append(f'{_cell(kind)}: {why[:300]}')
                    ctx.log(f'  {_cell(kind)}: run failed, again: {failed[-1]}')
            else:
                raise RuntimeError(f'{_cell(kind)} failed three times')
            s1 = _steal()
            r['steal_pct'] = 100.0 * (s1[0] - s0[0]) / max(s1[1] - s0[1], 1)
            runs[kind].append(r)
            lat = r['latency_s'] * 1e3
            ctx.log(f'  {_cell(kind)}: {r["stale"]:.0f} late of '
                    f'{r["states_after_first_command"]} ({_pct(r):.3f} %), latency p50 '
                    f'{np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, max '
                    f'{lat.max():.2f} ms; {r["scheduling"]} (load {os.getloadavg()[0]:.2f}, '
                    f'steal {r["steal_pct"]:.1f} %)')
    load1 = _load()
    jd = 5.0 if ctx.quick else 20.0
    jits = {}
    for prio in (0, RT_PRIORITY):
        for busy in (False, True):
            with BusyLoops(2 if busy else 0):
                jits[(prio, busy)] = sleep_jitter_at(prio, jd)
    jit = jits[(0, False)]

    def late(rs):
        a = np.array([_pct(r) for r in rs])
        return float(np.median(a)), float(np.percentile(a, 99))

    def lat(rs):
        a = np.concatenate([r['latency_s'] for r in rs]) * 1e6
        return float(np.median(a)), float(np.percentile(a, 99))

    def jpct(prio, busy):
        j = jits[(prio, busy)]
        return 100.0 * j['over_1ms'] / j['n']

    def cell(layout, prio=0, busy=False, rate=1000.0, dma=-1):
        return runs[(layout, rate, prio, busy, dma)]
    l1k, c1k, l500, d1k = cell('lean'), cell('composed'), cell('lean', rate=500.0), \
        cell('default')
    sleep_loop = 'bare sleep loop, same run: wake-ups > 1 ms late [%]'
    rows = [
        Row('DDS real time', f'1 kHz, {duration:g} s, 2 processes: late commands [%] '
            '(median, p99 over runs)', *late(l1k), '%', sleep_loop, jpct(0, False),
            jpct(0, False), "<= the sleep loop's", late(l1k)[0] <= jpct(0, False),
            samples=len(l1k)),
        Row('DDS real time', '1 kHz, composed (arm_sim + controller in one process): late '
            'commands [%]', *late(c1k), '%', sleep_loop, jpct(0, False), jpct(0, False),
            "<= the sleep loop's", late(c1k)[0] <= jpct(0, False), samples=len(c1k),
            note=f'2 processes: {late(l1k)[0]:.3f} %'),
        Row('DDS real time', '1 kHz, 2 processes: state-to-command latency (all states of all '
            'runs)', *lat(l1k), 'us', 'the same at 500 Hz', *lat(l500), 'p99 < 0.5 ms',
            lat(l1k)[1] < 500.0, samples=sum(len(r['latency_s']) for r in l1k)),
        Row('DDS real time', '1 kHz, composed: state-to-command latency', *lat(c1k), 'us',
            '2 processes, same run', *lat(l1k), 'p99 < 0.5 ms', lat(c1k)[1] < 500.0,
            samples=sum(len(r['latency_s']) for r in c1k)),
        Row('DDS real time', '1 kHz, before: default rclpy executor, no tuning: latency',
            *lat(d1k), 'us', 'lean (after), same rate', *lat(l1k), '-', None,
            samples=sum(len(r['latency_s']) for r in d1k),
            note=f'late commands {late(d1k)[0]:.2f} % (lean: {late(l1k)[0]:.2f} %)'),
    ]
    P = RT_PRIORITY
    for layout, where in (('lean', '2 processes'), ('composed', 'composed')):
        for busy in (False, True):
            rt, base = cell(layout, P, busy), cell(layout, 0, busy)
            load = ', two busy loops beside' if busy else ', alone'
            target = layout == 'lean' and busy  # the targets: the loaded 2 processes
            rows += [
                Row('DDS real time', f'1 kHz, {where}, thread_priority {P} + lock_memory'
                    f'{load}: late commands [%]', *late(rt), '%',
                    'the ordinary scheduler, same load', *late(base),
                    '<= 0.5 %' if target else '-', late(rt)[0] <= 0.5 if target else None,
                    samples=len(rt), note=f'bare sleep loop at FIFO {P}{load}: '
                    f'{jpct(P, busy):.3f} % over 1 ms late (ordinary: {jpct(0, busy):.3f} %)'),
                Row('DDS real time', f'1 kHz, {where}, thread_priority {P} + lock_memory'
                    f'{load}: state-to-command latency', *lat(rt), 'us',
                    'the ordinary scheduler, same load', *lat(base),
                    'p99 < 0.5 ms' if target else '-', lat(rt)[1] < 500.0 if target else None,
                    samples=sum(len(r['latency_s']) for r in rt)),
            ]
        polled, halted = cell(layout, P, dma=0), cell(layout, P)
        rows += [
            Row('DDS real time', f'1 kHz, {where}, thread_priority {P} + lock_memory + '
                'cpu_dma_latency 0, alone: late commands [%]', *late(polled), '%',
                'without cpu_dma_latency, same run', *late(halted), '-', None,
                samples=len(polled)),
            Row('DDS real time', f'1 kHz, {where}, thread_priority {P} + lock_memory + '
                'cpu_dma_latency 0, alone: state-to-command latency', *lat(polled), 'us',
                'without cpu_dma_latency, same run', *lat(halted), '-', None,
                samples=sum(len(r['latency_s']) for r in polled)),
        ]
    lines = ['| run | scheduling | beside | late commands | late [%] | of them: arm_sim woke '
             'late / runs / longest | latency p50 | p99 | max | achieved | steal |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for (layout, rate, prio, busy, dma), rs in runs.items():
        for r in rs:
            x = r['latency_s'] * 1e6
            got = '; '.join(r['scheduling']) or '?'
            got += ''.join(f'; CPU latency held to {us} us' for us in r['latency_held'])
            lines.append(f'| {layout} {rate:.0f} Hz | {got} | '
                         f'{"2 busy loops" if busy else "-"} | {r["stale"]:.0f} of '
                         f'{r["states_after_first_command"]} | {_pct(r):.3f} | '
                         f'{r["late_sim_woke_late"]} / {r["late_runs"]} / '
                         f'{r["late_longest_run"]} | '
                         f'{np.median(x):.0f} us | {np.percentile(x, 99):.0f} us | '
                         f'{x.max() / 1e3:.2f} ms | {r.get("rate", 0):.1f} Hz | '
                         f'{r["steal_pct"]:.1f} % |')
    jl = ['| sleep loop | beside | wake-ups > 1 ms late | p50 | p99 | max |',
          '|---|---|---|---|---|---|']
    for (prio, busy), j in jits.items():
        jl.append(f'| {"FIFO %d" % prio if prio else "ordinary"} | '
                  f'{"2 busy loops" if busy else "-"} | {j["over_1ms"]} of {j["n"]} '
                  f'({100.0 * j["over_1ms"] / j["n"]:.3f} %) | {j["p50"]:.0f} us | '
                  f'{j["p99"]:.0f} us | {j["max"]:.0f} us |')
    if failed:
        lines += ['', 'Runs that stopped before the end (repeated): '
                  + '; '.join(f'`{f}`' for f in failed)]
    details = REALTIME_DETAILS.format(duration=duration, repeat=repeat, load0=load0,
                                      load1=load1, table='\n'.join(lines), j=jit,
                                      jpct=jpct(0, False), jtable='\n'.join(jl), jd=jd,
                                      jsec=jit['n'] / 1000.0, p50=lat(l1k)[0] / 1e3,
                                      spare=1.0 - lat(l1k)[0] / 1e3, P=P,
                                      spare500=2.0 - lat(l500)[0] / 1e3, late=late(l1k)[0],
                                      rt_lean=late(cell('lean', P))[0],
                                      rt_lean_busy=late(cell('lean', P, True))[0],
                                      rt_comp=late(cell('composed', P))[0],
                                      rt_comp_busy=late(cell('composed', P, True))[0],
                                      jfifo=jpct(P, False), jfifo_busy=jpct(P, True),
                                      idle_sentence=_idle_sentence(
                                          late(cell('lean', P))[0],
                                          late(cell('lean', P, True))[0], P),
                                      rt_lean_dma=late(cell('lean', P, dma=0))[0],
                                      rt_comp_dma=late(cell('composed', P, dma=0))[0],
                                      p99_lean=lat(cell('lean', P))[1],
                                      p99_lean_dma=lat(cell('lean', P, dma=0))[1],
                                      jfifo_max=jits[(P, True)]['max'],
                                      verdict=_verdict(late, lat, cell(layout='lean', prio=P,
                                                                       busy=True),
                                                       cell(layout='composed', prio=P,
                                                            busy=True)))
    return Result(rows, details)


REALTIME_DETAILS = """
Method: arm_sim in real time (`lockstep: false`, absolute deadlines) and smc_controller
(law (5), paper 000's set-point, `use_sim_time: false`, `state_timeout: 1000`), two
processes, {duration:g} s,
sample_time 1 ms and 2 ms, {repeat} run(s) of each cell (one after the other: each cell's
runs see the machine at another moment), the same two
nodes in one process at 1 kHz (composed: `python -m tvsl_control.nodes.compose --no-recorder`;
arm_sim's real-time thread publishes the state into the controller's reader inside the
process, the one spin loop takes it, and arm_sim's command subscription takes the answer in the
same pass: one thread woken per period instead of five) and one run of the default nodes at
1 kHz. arm_sim records when it publishes each state and when each command
arrives (monotonic clock, `TVSL_TIMING_FILE`). Latency of a state: from just before its
publication to the first command received after it (the answer to it; in real time the
controller answers the newest state it has). Late command: a step integrated without a fresh
command (arm_sim's own count of steps without a fresh command), over the states published
after the first command. Load average at start / end: {load0} / {load1}.

Scheduling and load, side by side: at 1 kHz, both layouts at the ordinary scheduler and with
`thread_priority: {P}` + `lock_memory: true` on both nodes (nodes/scheduling.py: SCHED_FIFO on
every thread of the process, Fast DDS's included; the column says what the nodes logged they
got), alone and with two `python3 -c "while True: pass"` beside them (at the ordinary
scheduler, whatever the bench runs at, killed after the run). The FIFO processes are
sleeping loops bounded by `timeout`. "arm_sim woke late": late states whose successor came
less than 3/4 of a period after them (arm_sim's own thread published the state late); runs:
how many stretches of consecutive late states, and the longest. Steal: the hypervisor's share
of the CPUs over the run (/proc/stat).

{table}

The bare sleep loop (below) at the same priorities and load, {jd:g} s each, in a child process:

{jtable}

What the scheduling buys (this run). At the ordinary scheduler the late commands are
{late:.2f} % of the steps (2 processes, alone) and the bare sleep loop beside them misses
{jpct:.2f} % of its 1 ms deadlines: the nodes share the two vCPUs with whatever else runs
(the load column), and a wake-up waits for the CFS scheduler's turn. With `thread_priority:
{P}` every thread of both nodes preempts ordinary work the moment it wakes: 2 processes
{rt_lean:.3f} % alone and {rt_lean_busy:.3f} % with the two busy loops beside, composed
{rt_comp:.3f} % / {rt_comp_busy:.3f} %; the bare sleep loop at FIFO {P} {jfifo:.3f} % /
{jfifo_busy:.3f} % (max {jfifo_max:.0f} us late beside the busy loops).

Idle CPUs: {idle_sentence} Between periods the vCPUs are idle, and this guest's idle
driver (cpuidle haltpoll, with `guest_halt_poll_ns=0` on the kernel command line)
halts them at once; a halted vCPU comes back through the hypervisor, and the two-process round
trip wakes five threads a period. With `cpu_dma_latency: 0` (nodes/scheduling.py: the Linux PM
QoS request cyclictest makes, held by the controller while it runs, machine-wide) idle CPUs
poll instead of halting: alone, 2 processes {rt_lean:.3f} % -> {rt_lean_dma:.3f} % late
commands (p99 latency {p99_lean:.0f} -> {p99_lean_dma:.0f} us), composed {rt_comp:.3f} % ->
{rt_comp_dma:.3f} %. Not measured beside the busy loops: there the CPUs never idle.

What the remaining late commands are (profiled when this figure was added: 2 processes at
FIFO 50 + lock_memory with the two busy loops, 12 s, the host loaded by other jobs, load
average ~17; py-spy 0.4 `record --nonblocking --threads` on both nodes, and arm_sim's timing
file): the nodes' own Python work is a few per cent of each period (the controller's spin
loop sits in `rcl_wait` for all but ~1 % of the samples: `TvslLaw.step`, the callback, the
CDR decode and publish; arm_sim's real-time thread in its RK4 sub-steps and the publish), so
no late command is the nodes computing for too long. They come in short runs (224 late of
11994 in 162 runs, the longest 9 states); a third of them (77) are arm_sim's own real-time
thread waking late (the state was published late and the next one on time), the rest answers
that took more than a period through the five wake-ups of the round trip (arm_sim's real-time
thread, the controller's DDS listener and spin loop, arm_sim's listener and spin loop). The
busy loops cannot delay a FIFO thread (the bare FIFO sleep loop beside them, above); what
does is the five FIFO threads of one priority queueing for two vCPUs (FIFO threads of equal
priority do not preempt each other), the kernel's own work on their CPUs, and stalls of
several milliseconds (arm_sim's worst lateness in the two profiled runs: 15 and 29 ms; the
bare FIFO sleep loop, no ROS, saw up to ~2 ms in these runs). The composed layout, one
process and one wake-up per period, has fewer of them. The issue's target, at most 0.5 % late commands in 2
processes with the busy loops and p99 < 0.5 ms: {verdict}
"""
