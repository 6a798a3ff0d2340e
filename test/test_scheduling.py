"""thread_priority, lock_memory, cpu_affinity, cpu_dma_latency (nodes/scheduling.py): applied
where permitted, one warning where not, refused with lockstep, read-only through the parameter
service.

Real-time priority only for loops that sleep and bounded in time: the nodes here run in real
time (arm_sim's stepping thread sleeps to its deadlines, the controller waits for states), at
priority 10, for a few seconds; the lockstep case is refused before anything is applied (and
with no controller a lockstep arm_sim would only wait).
"""
from __future__ import annotations

import os
import struct
import subprocess
import sys

import yaml
from sensor_msgs.msg import JointState

from test_nodes import CTL, PAPER000, SIM, Params, Probe, finish, summary_numbers, wait_until
from tvsl_control.core.params.spec import ParameterError
from tvsl_control.nodes import scheduling

import pytest

PRIO = 10
CPU = (os.cpu_count() or 1) - 1  # the last CPU: a mask that differs from the default one
DENY = ['prlimit', '--rtprio=0:0', '--memlock=65536:65536', 'setpriv',
        '--inh-caps=-sys_nice,-ipc_lock', '--bounding-set=-sys_nice,-ipc_lock']


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


def policies(pid: int) -> dict:
    """{tid: (thread name, policy, priority, cpus)} of every thread of `pid`."""
    out = {}
    for t in os.listdir(f'/proc/{pid}/task'):
        tid = int(t)
        try:
            with open(f'/proc/{pid}/task/{t}/comm') as f:
                name = f.read().strip()
            out[tid] = (name, os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
                        os.sched_getaffinity(tid))
        except (ProcessLookupError, FileNotFoundError):
            pass
    return out


LATENCY = 7  # us: a request no other holder here makes (the kernel's default is 2e9)


def cpu_latency_now() -> int:
    """The CPU latency [us] the kernel holds the CPUs to now: the least of the open requests."""
    with open(scheduling.DMA_LATENCY, 'rb') as f:
        return struct.unpack('<i', f.read(4))[0]


def vm_locked_kb(pid: int) -> int:
    with open(f'/proc/{pid}/status') as f:
        line = next(ln for ln in f if ln.startswith('VmLck:'))
    return int(line.split()[1])


def test_priority_memory_lock_and_affinity_reach_every_thread(ros, probe, tmp_path):
    """arm_sim (real time) from a params file, smc_controller from -p: every thread of each --
    Fast DDS's included, created after the call -- is SCHED_FIFO 10 on the one CPU, the memory
    is locked; `ros2 param get` shows the values and a `set` is refused as read-only."""
    states = probe.collect(JointState, 'joint_states')
    probe.start()
    doc = yaml.safe_load(open(PAPER000))
    doc['arm_sim']['ros__parameters'].update(
        lockstep=False, duration=0.0, publish_clock=False, thread_priority=PRIO,
        lock_memory=True, cpu_affinity=[CPU])
    path = tmp_path / 'rt.yaml'
    path.write_text(yaml.safe_dump(doc))
    sim = ros.start(SIM, '--ros-args', '--params-file', str(path))
    before = cpu_latency_now()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'use_sim_time:=false',
                    '-p', f'thread_priority:={PRIO}', '-p', 'lock_memory:=true',
                    '-p', f'cpu_affinity:=[{CPU}]', '-p', f'cpu_dma_latency:={LATENCY}')
    try:
        wait_until(lambda: len(states) > 200, 60.0, 'arm_sim and the controller in real time')
        # the kernel's PM QoS takes the least request: the controller's while it runs
        assert cpu_latency_now() == min(before, LATENCY), (before, cpu_latency_now())
        for proc in (sim, ctl):
            threads = policies(proc.pid)
            print(proc.args[2], sorted(threads.values()))
            # the Python main thread, Fast DDS's receive/event/flow threads, the executor's
            assert len(threads) >= 5, threads
            assert sum(name.startswith('dds.') for name, *_ in threads.values()) >= 3
            # every thread at PRIO but the controller's motion design thread, one below the
            # loop (nodes/motion_start.py: the loop preempts it)
            assert all(pol == os.SCHED_FIFO and prio == (PRIO - 1 if name == 'motion_design'
                                                          else PRIO)
                       for name, pol, prio, _ in threads.values()), threads
            assert sum(name == 'motion_design' for name, *_ in threads.values()) == \
                (proc is ctl), threads
            assert all(cpus == {CPU} for *_, cpus in threads.values()), threads
            assert vm_locked_kb(proc.pid) > 50_000  # the interpreter, numpy, Pinocchio, DDS
        for node in ('arm_sim', 'smc_controller'):
            params = Params(probe, node)
            assert params.value('thread_priority') == PRIO
            assert params.value('lock_memory') is True
            assert params.value('cpu_affinity') == [CPU]
            assert params.value('cpu_dma_latency') == (LATENCY if node == 'smc_controller'
                                                       else -1)
            res = params.set('thread_priority', 0)
            assert not res.successful and 'read-only' in res.reason, res
            assert params.value('thread_priority') == PRIO
    finally:
        outs = [ros.stop(p) for p in (ctl, sim)]
    assert cpu_latency_now() == before, 'the request ended with the controller'
    for out in outs:
        print(out)
        assert f'scheduling: SCHED_FIFO {PRIO} on' in out and 'memory locked' in out, out
        assert f'CPUs [{CPU}]' in out
        assert 'not granted' not in out
    assert f'CPU wake-up latency held to {LATENCY} us' in outs[0], outs[0]
    assert 'wake-up latency' not in outs[1], 'arm_sim asked for none'


def test_cpu_dma_latency_is_read_merged_and_refused_by_its_rule():
    """In-process: the value from -p and params files, the lowest of composed nodes', a value
    below -1 refused naming the rule; a request the kernel file refuses is one warning part.
    (The refusal uses a path that cannot be opened: as root here /dev/cpu_dma_latency always
    can be, and a node test cannot take that permission away without another user.)"""
    args = ['--ros-args', '-p', 'cpu_dma_latency:=0']
    assert scheduling.request('smc_controller', args).cpu_dma_latency == 0
    assert scheduling.request('smc_controller', ['--ros-args']).cpu_dma_latency == -1
    assert not scheduling.request('arm_sim', args).ordinary
    both = scheduling.merged(scheduling.Request(cpu_dma_latency=20),
                             scheduling.Request(), scheduling.Request(cpu_dma_latency=5))
    assert both.cpu_dma_latency == 5
    assert scheduling.merged(scheduling.Request(), scheduling.Request()).cpu_dma_latency == -1
    for bad in ('-2', 'true', '1.5'):
        with pytest.raises(ParameterError, match=r'cpu_dma_latency = .* must be an integer >= 0'):
            scheduling.request('arm_sim', ['--ros-args', '-p', f'cpu_dma_latency:={bad}'])
    failed = scheduling._hold_latency(0, '/nonexistent/cpu_dma_latency')
    assert failed == 'cpu_dma_latency 0: /nonexistent/cpu_dma_latency: No such file or directory'
    assert 'write access to /dev/cpu_dma_latency' in scheduling.HOW_TO


def test_without_the_permission_one_warning_and_the_node_runs_on(ros):
    """Under prlimit --rtprio=0:0 --memlock=64k and without CAP_SYS_NICE / CAP_IPC_LOCK: one
    warning naming what to configure; the real-time run finishes as without the request."""
    proc = subprocess.Popen(
        [*DENY, sys.executable, '-m', SIM, '--ros-args', '-p', 'lockstep:=false',
         '-p', 'duration:=1.0', '-p', f'thread_priority:={PRIO}', '-p', 'lock_memory:=true'],
        env=ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    ros.procs.append(proc)
    rc, out = finish(ros, proc, timeout=60.0)
    print(out)
    assert rc == 0, out
    warnings = [ln for ln in out.splitlines() if 'real-time scheduling not granted' in ln]
    assert len(warnings) == 1, out
    (w,) = warnings
    assert '[WARN]' in w
    for what in ('SCHED_FIFO not permitted (rtprio limit 0', 'memlock limit is 65536 bytes',
                 'limits.conf', 'rtprio 99', 'memlock unlimited', 'CAP_SYS_NICE',
                 '--cap-add=sys_nice', '--ulimit rtprio=99', 'The node runs on'):
        assert what in w, what
    assert 'scheduling: the ordinary scheduler, memory not locked' in out
    assert summary_numbers(out)['steps'] == 500  # 1 s at 500 Hz: it ran on


@pytest.mark.parametrize('how', ['-p', 'params-file'])
def test_priority_with_lockstep_is_refused_naming_the_rule(ros, tmp_path, how):
    """thread_priority > 0 with lockstep: true exits 2 before anything is applied (a lockstep
    loop never sleeps: at SCHED_FIFO with no RT throttling it would keep its CPU)."""
    if how == '-p':
        args = ['-p', 'lockstep:=true', '-p', f'thread_priority:={PRIO}']
    else:
        path = tmp_path / 'lockstep.yaml'
        path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'thread_priority': PRIO}},
                                        'arm_sim': {'ros__parameters': {'lockstep': True}}}))
        args = ['--params-file', str(path)]
    proc = ros.start(SIM, '--ros-args', *args)
    rc, out = finish(ros, proc, timeout=30.0)
    print(out)
    assert rc == 2, out
    lines = [ln for ln in out.splitlines()
             if f'thread_priority = {PRIO} with lockstep: true is refused' in ln]
    assert len(lines) == 1 and 'never sleeps' in lines[0], out
    assert 'Traceback' not in out and 'scheduling:' not in out
