"""The real-time figure: arm_sim at 1 kHz and 500 Hz with smc_controller through DDS, late
commands and state-to-command latency, beside the machine's bare sleep loop."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from .dds_common import (CONTROLLER_READY, PAPER000, Proc, _load, _node, _wait_for_text,
                         domain_id, node_env, sim_summary)
from .harness import Result, Row, figure


def run_realtime(workdir: Path, *, lean: bool, rate: float, duration: float,
                 law: str = 'tvsl', cpus: dict | None = None, composed: bool = False) -> dict:
    """arm_sim in real time at `rate` Hz and smc_controller, `duration` s: late commands and
    the state-to-command latency measured inside arm_sim (TVSL_TIMING_FILE). The controller's
    state_timeout is 1000 periods: a stall of the machine must not turn the latency run into a
    fault-handling run (zero torque, a new motion). `composed`: the two nodes in one process
    (nodes/compose.py ``--no-recorder``) instead of two."""
    workdir.mkdir(parents=True, exist_ok=True)
    timing = workdir / 'timing.npz'
    env = node_env(domain_id(), lean)
    cpus = cpus or {}
    T = 1.0 / rate
    sim_p = [f'sample_time:={T!r}', 'lockstep:=false', 'publish_clock:=false',
             f'duration:={duration}']
    ctl_p = [f'sample_time:={T!r}', f'law:={law}', 'use_sim_time:=false', 'state_timeout:=1000']
    procs = {}
    try:
        if composed:
            args = ['-m', 'tvsl_control.nodes.compose', '--no-recorder']
            for role, pairs in (('sim', sim_p), ('controller', ctl_p)):
                args += [a for pair in pairs for a in (f'--{role}', pair)]
            procs['sim'] = Proc([*args, '--ros-args', '--params-file', str(PAPER000)],
                                {**env, 'TVSL_TIMING_FILE': str(timing)},
                                workdir / 'composed.log', cpus.get('sim'))
        else:
            common = ['--params-file', str(PAPER000)]
            procs['controller'] = _node('smc_controller', *common,
                                        *[a for pair in ctl_p for a in ('-p', pair)], env=env,
                                        log=workdir / 'controller.log',
                                        cpus=cpus.get('controller'))
            _wait_for_text(procs['controller'], [CONTROLLER_READY], 60.0,
                           'the controller did not start')
            procs['sim'] = _node('arm_sim', *common, *[a for pair in sim_p for a in ('-p', pair)],
                                 env={**env, 'TVSL_TIMING_FILE': str(timing)},
                                 log=workdir / 'sim.log', cpus=cpus.get('sim'))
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
    return {'latency_s': lat, 'late_by_timing': int(late.sum()), 'answered_states': int(ok.sum()),
            'states_after_first_command': int(len(pub))}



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


REALTIME_KINDS = (('lean', 1000.0), ('composed', 1000.0), ('lean', 500.0), ('default', 1000.0))


@figure('dds_realtime', title='Real time through DDS: 1 kHz vs 500 Hz, 60 s',
        order=71, quick_note='quick mode: 10 s runs, 1 of each')
def realtime_figure(ctx) -> Result:
    repeat = 1 if ctx.quick else 3
    duration = 10.0 if ctx.quick else 60.0
    tmp = Path(ctx.tmpdir)
    runs = {k: [] for k in REALTIME_KINDS}
    failed = []
    load0 = _load()
    for i in range(repeat):
        for kind, rate in REALTIME_KINDS:
            if kind == 'default' and i > 0:
                continue  # the "before" once per suite run: it is far from the target
            for attempt in range(3):
                try:
                    r = run_realtime(tmp / f'rt_{kind}_{rate:.0f}_{i}_{attempt}',
                                     lean=kind != 'default', rate=rate, duration=duration,
                                     composed=kind == 'composed')
                    break
                except RuntimeError as exc:  # arm_sim stopped (diverged): noted, run again
                    text = str(exc).splitlines()
                    why = next((ln for ln in text if 'ERROR' in ln or 'diverged' in ln),
                               text[-1] if text else '')
                    failed.append(f'{kind} {rate:.0f} Hz: {why[:300]}')
                    ctx.log(f'  {kind} {rate:.0f} Hz: run failed, again: {failed[-1]}')
            else:
                raise RuntimeError(f'{kind} {rate:.0f} Hz failed three times')
            runs[(kind, rate)].append(r)
            lat = r['latency_s'] * 1e3
            ctx.log(f'  {kind:7s} {rate:.0f} Hz: {r["stale"]:.0f} late of '
                    f'{r["states_after_first_command"]} ({_pct(r):.3f} %), latency p50 '
                    f'{np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, max '
                    f'{lat.max():.2f} ms (load {os.getloadavg()[0]:.2f})')
    load1 = _load()
    jit = sleep_jitter(duration=5.0 if ctx.quick else 20.0)

    def late(rs):
        a = np.array([_pct(r) for r in rs])
        return float(np.median(a)), float(np.percentile(a, 99))

    def lat(rs):
        a = np.concatenate([r['latency_s'] for r in rs]) * 1e6
        return float(np.median(a)), float(np.percentile(a, 99))
    l1k, c1k, l500, d1k = (runs[k] for k in REALTIME_KINDS)
    jpct = 100.0 * jit['over_1ms'] / jit['n']
    sleep_loop = 'bare sleep loop, same run: wake-ups > 1 ms late [%]'
    rows = [
        Row('DDS real time', f'1 kHz, {duration:g} s, 2 processes: late commands [%] '
            '(median, p99 over runs)', *late(l1k), '%', sleep_loop, jpct, jpct,
            "<= the sleep loop's", late(l1k)[0] <= jpct, samples=len(l1k)),
        Row('DDS real time', '1 kHz, composed (arm_sim + controller in one process): late '
            'commands [%]', *late(c1k), '%', sleep_loop, jpct, jpct, "<= the sleep loop's",
            late(c1k)[0] <= jpct, samples=len(c1k),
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
    lines = ['| run | rate | late commands | late [%] | latency p50 | p99 | max | achieved |',
             '|---|---|---|---|---|---|---|---|']
    for (kind, rate), rs in runs.items():
        for r in rs:
            x = r['latency_s'] * 1e6
            lines.append(f'| {kind} | {rate:.0f} Hz | {r["stale"]:.0f} of '
                         f'{r["states_after_first_command"]} | {_pct(r):.3f} | '
                         f'{np.median(x):.0f} us | {np.percentile(x, 99):.0f} us | '
                         f'{x.max() / 1e3:.2f} ms | {r.get("rate", 0):.1f} Hz |')
    if failed:
        lines += ['', 'Runs that stopped before the end (repeated): '
                  + '; '.join(f'`{f}`' for f in failed)]
    details = REALTIME_DETAILS.format(duration=duration, repeat=repeat, load0=load0,
                                      load1=load1, table='\n'.join(lines), j=jit,
                                      jpct=100.0 * jit['over_1ms'] / jit['n'],
                                      jsec=jit['n'] / 1000.0, p50=lat(l1k)[0] / 1e3,
                                      spare=1.0 - lat(l1k)[0] / 1e3,
                                      spare500=2.0 - lat(l500)[0] / 1e3, late=late(l1k)[0])
    return Result(rows, details)


REALTIME_DETAILS = """
Method: arm_sim in real time (`lockstep: false`, absolute deadlines) and smc_controller
(law (5), paper 000's set-point, `use_sim_time: false`, `state_timeout: 1000`), two
processes, {duration:g} s,
sample_time 1 ms and 2 ms, {repeat} run(s) of each lean rate (alternating), the same two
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

{table}

What stands in the way at 1 kHz. The median latency is set by the same costs as the lockstep
step (see that figure: a wake-up across the two vCPUs and a publish to a reader in another
process cost tens of microseconds each here; the controller's callback itself ~40 us). The
late commands come from the machine: a plain Python loop with no ROS at all, sleeping to
absolute 1 ms deadlines with 0.1 ms of work each (`sleep_jitter`, run right after the
figure), woke more than 1 ms late {j[over_1ms]} times in {jsec:g} s ({jpct:.2f} % of its
periods; p50 {j[p50]:.0f} us, p99 {j[p99]:.0f} us, max {j[max]:.0f} us late). A state's round
trip needs five wake-ups in a row (arm_sim's real-time thread, the controller's listener
thread and its spin loop, arm_sim's listener thread and its spin loop), and here it has
{spare:.2f} ms to spare after its {p50:.2f} ms median: five threads, each of which misses by
that much now and then, make the {late:.2f} % of late commands of the lean runs (0.95 % on the
Intel Xeon host where issue 13 measured it, whose median was ~0.3 ms and where a numpy call
cost a third of what it costs here); any other work on the two vCPUs (the load column)
adds to it. At 500 Hz the margin is {spare500:.2f} ms and the same hiccups cost far fewer
steps. The p99 latency target is missed for the same reasons: the median, {p50:.2f} ms of the
0.5 ms, goes to the two deliveries and the callback before any hiccup. What would be needed: the controller and arm_sim in one
process (no deliveries between processes), or a core each, reserved (isolcpus) and polled,
which a 2-vCPU machine shared with other work cannot give. The composed layout removes the
deliveries between processes but puts arm_sim's real-time thread and the spin loop under one
GIL: a thread descheduled while it holds the GIL (other work on the vCPUs) stalls the other
too, which two processes do not share; on a loaded machine that can make it the slower of the
two (the rows above, same run).
"""
