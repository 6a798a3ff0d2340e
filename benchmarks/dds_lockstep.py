"""The lockstep figure: arm_sim + smc_controller + mcap_recorder through DDS, and its probes
(the node work alone, the wake-up and publish costs, the two-hop floor)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .dds_common import (CONTROLLER_READY, PAPER000, PINNED, CpuSampler, Proc, _load, _node,
                         _wait_for_text, cpu_budget, domain_id, node_env, recorder_counts,
                         sim_summary)
from .harness import Result, Row, figure


def run_lockstep(workdir: Path, *, lean: bool, recorder: bool, duration: float = 6.0,
                 extra_env: dict | None = None, cpus: dict | None = None) -> dict:
    """Paper 000 in lockstep through arm_sim + smc_controller (+ mcap_recorder), T = 2 ms,
    publish_clock true (the scenario file): arm_sim's real-time factor and the counts."""
    workdir.mkdir(parents=True, exist_ok=True)
    timing = workdir / 'timing.npz'
    env = node_env(domain_id(), lean, **(extra_env or {}))
    cpus = cpus or {}
    params = ['--params-file', str(PAPER000)]
    procs = {}
    sampler = None
    try:
        if recorder:
            procs['recorder'] = _node('mcap_recorder', '-p', f'output:={workdir / "bag"}',
                                      env=env, log=workdir / 'recorder.log',
                                      cpus=cpus.get('recorder'))
        procs['controller'] = _node('smc_controller', *params, env=env,
                                    log=workdir / 'controller.log', cpus=cpus.get('controller'))
        if recorder:  # the recorder hears the controller before the run starts
            _wait_for_text(procs['recorder'], [f'subscribed to {t} ' for t in (
                '/effort_controller/commands', '/smc_controller/reference',
                '/smc_controller/sliding')], 60.0, 'the recorder did not subscribe')
        else:
            _wait_for_text(procs['controller'], [CONTROLLER_READY], 60.0,
                           'the controller did not start')
        procs['sim'] = _node('arm_sim', *params, '-p', f'duration:={duration}', '-p',
                             f'wait_for_subscribers:={2 if recorder else 1}',
                             env={**env, 'TVSL_TIMING_FILE': str(timing)},
                             log=workdir / 'sim.log', cpus=cpus.get('sim'))
        sampler = CpuSampler(procs)
        rc = procs['sim'].wait(120.0 + 20 * duration)
        sim_text = procs['sim'].text()
        if rc != 0:
            raise RuntimeError(f'arm_sim exited with {rc}:\n{sim_text[-2000:]}')
        time.sleep(0.3)  # the last command and reference reach the recorder
    finally:
        if sampler is not None:
            sampler.stop()
        for name in ('controller', 'recorder', 'sim'):
            if name in procs:
                procs[name].stop()
    out = sim_summary(sim_text)
    with np.load(timing) as z:
        out['budget'] = cpu_budget(sampler, z['published_ns'])
    out['cpu'] = {k: p.cpu for k, p in procs.items()}
    out['cpu_per_step_us'] = {k: 1e6 * (c or 0.0) / max(out['steps'], 1)
                              for k, c in out['cpu'].items()}
    if recorder:
        out['recorded'] = recorder_counts(procs['recorder'].text())
    return out



def run_wall(workdir: Path, *, layout: str, wall: float = 30.0, lean: bool = True,
             cpus: dict | None = None, executor: str | None = None) -> dict:
    """Paper 000 in lockstep for `wall` seconds of wall clock counted from the first process
    start (the issue's count: start-up included), arm_sim without a `duration`, then SIGINT:
    ``rtf_wall`` = simulated time reached / `wall`. `layout` 'processes' (mcap_recorder,
    smc_controller, arm_sim as three processes, as tvsl_demo) or 'composed' (the three nodes
    in one process, nodes/compose.py, as ``tvsl_demo --compose``). Also arm_sim's own factor
    (first step to last answer), the recorder's counts and the per-thread CPU budget.
    `executor`: TVSL_EXECUTOR for the nodes (nodes/executor.py; None: as `lean` says)."""
    workdir.mkdir(parents=True, exist_ok=True)
    timing = workdir / 'timing.npz'
    env = node_env(domain_id(), lean, **({'TVSL_EXECUTOR': executor} if executor else {}))
    cpus = cpus or {}
    bag = workdir / 'bag'
    params = ['--params-file', str(PAPER000)]
    procs = {}
    sampler = None
    t0 = time.monotonic()
    try:
        if layout == 'composed':
            procs['composed'] = Proc(
                ['-m', 'tvsl_control.nodes.compose', '--sim', 'duration:=0.0', '--recorder',
                 f'output:={bag}', '--ros-args', *params],
                {**env, 'TVSL_TIMING_FILE': str(timing)}, workdir / 'composed.log',
                cpus.get('composed'))
            sim_proc = rec_proc = procs['composed']
        else:
            procs['recorder'] = _node('mcap_recorder', '-p', f'output:={bag}', env=env,
                                      log=workdir / 'recorder.log', cpus=cpus.get('recorder'))
            procs['controller'] = _node('smc_controller', *params, env=env,
                                        log=workdir / 'controller.log',
                                        cpus=cpus.get('controller'))
            _wait_for_text(procs['recorder'], [f'subscribed to {t} ' for t in (
                '/effort_controller/commands', '/smc_controller/reference',
                '/smc_controller/sliding')], wall, 'the recorder did not subscribe')
            procs['sim'] = _node('arm_sim', *params, '-p', 'duration:=0.0', '-p',
                                 'wait_for_subscribers:=2',
                                 env={**env, 'TVSL_TIMING_FILE': str(timing)},
                                 log=workdir / 'sim.log', cpus=cpus.get('sim'))
            sim_proc, rec_proc = procs['sim'], procs['recorder']
        sampler = CpuSampler(procs)
        while time.monotonic() < t0 + wall:
            if sim_proc.p.poll() is not None:
                raise RuntimeError(f'arm_sim ended early:\n{sim_proc.text()[-2000:]}')
            time.sleep(0.02)
        sim_proc.stop()  # SIGINT: arm_sim stops stepping and logs how far it got
        sim_text = sim_proc.text()
    finally:
        if sampler is not None:
            sampler.stop()
        for name in ('sim', 'controller', 'recorder', 'composed'):
            if name in procs:
                procs[name].stop()
    try:
        out = sim_summary(sim_text)
    except RuntimeError:
        if 'KeyboardInterrupt' not in sim_text:
            raise
        # the budget ran out before arm_sim was up (a loaded machine): no step in `wall`
        out = {'steps': 0, 'sim': 0.0, 'wall': 0.0, 'rtf': 0.0}
    out['rtf_wall'] = out['sim'] / wall
    out['startup'] = wall - out['wall']  # before arm_sim's first step (its wall time is after)
    out['layout'] = layout
    out['budget'] = {}
    if timing.exists():
        with np.load(timing) as z:
            out['budget'] = cpu_budget(sampler, z['published_ns'])
    out['cpu'] = {k: p.cpu for k, p in procs.items()}
    try:
        out['recorded'] = recorder_counts(rec_proc.text())
    except RuntimeError:
        out['recorded'] = {}
    return out


def _serve(ex, seconds: float) -> dict:
    """A worker's passive side: spin until SIGINT / shutdown or `seconds`."""
    import rclpy
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end and rclpy.ok():
            ex.spin_once(0.1)
    except Exception:  # noqa: BLE001 -- stopped by SIGINT/shutdown
        pass
    return {}


def pingpong(workdir: Path, rounds: int = 3000) -> dict:
    """The floor of a lockstep step: JointState -> Float64MultiArray -> the next JointState
    between two nodes doing no work, with the nodes' QoS, codecs and lean loop: median and p99
    round trip [us] across two processes and inside one (two nodes of one context), and the
    real-time factor at T = 2 ms that each round trip alone allows."""
    env = node_env(domain_id(), True)
    echo = Proc(['-m', 'benchmarks.dds_figures', 'pingpong', 'echo'], env,
                workdir / 'pingpong_echo.log')
    try:
        ping = Proc(['-m', 'benchmarks.dds_figures', 'pingpong', 'ping',
                     '--rounds', str(rounds)], env, workdir / 'pingpong_ping.log')
        ping.wait(180.0)
        two = json.loads(ping.text().strip().splitlines()[-1])
    finally:
        echo.stop()
    one = Proc(['-m', 'benchmarks.dds_figures', 'pingpong', 'both', '--rounds',
                str(rounds)], env, workdir / 'pingpong_both.log')
    one.wait(180.0)
    return {'two processes': two, 'one process': json.loads(one.text().strip().splitlines()[-1])}


def _pingpong(role: str, rounds: int = 3000) -> dict:
    """Worker of :func:`pingpong`: 'echo' answers each state with a command; 'ping' sends a
    state, waits for the answer, `rounds` times; 'both' is the two in one process."""
    from tvsl_control.nodes import codecs, dds, executor
    dds.apply_dds_profile()
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    nodes, got = [], []
    if role in ('echo', 'both'):  # smc_controller's QoS: best-effort state, depth-1000 command
        ctl = rclpy.create_node('pingpong_echo')
        cmd = Float64MultiArray(data=[0.0, 0.0])
        cmd_pub = codecs.publisher(ctl.create_publisher(Float64MultiArray, 'pp_cmd',
                                                        QoSProfile(depth=1000)))
        ctl.create_subscription(JointState, 'pp_state', lambda m: cmd_pub.publish(cmd),
                                executor.state_qos())
        nodes.append(ctl)
    if role in ('ping', 'both'):  # arm_sim's QoS: reliable depth-1000 state, depth-1 command
        sim = rclpy.create_node('pingpong_ping')
        state_pub = codecs.publisher(sim.create_publisher(JointState, 'pp_state',
                                                          QoSProfile(depth=1000)))
        sim.create_subscription(Float64MultiArray, 'pp_cmd', lambda m: got.append(1),
                                QoSProfile(depth=1))
        nodes.append(sim)
    ex = executor.make_executor(nodes)
    if role == 'echo':
        return _serve(ex, 170.0)
    msg = JointState(name=['joint1', 'joint2'], position=[1.0, 2.0], velocity=[0.0, 0.0],
                     effort=[0.0, 0.0])
    deadline = time.monotonic() + 60.0
    while (state_pub.get_subscription_count() < 1 or cmd_pub_count(sim) < 1) and \
            time.monotonic() < deadline:
        ex.spin_once(0.01)
    rtt = np.empty(rounds)
    for i in range(rounds + 100):
        n = len(got)
        t0 = time.perf_counter_ns()
        state_pub.publish(msg)
        while len(got) == n:
            ex.spin_once(0.2)
            if len(got) == n and time.perf_counter_ns() - t0 > 200_000_000:
                state_pub.publish(msg)  # a best-effort state lost: again (as arm_sim does)
                t0 = time.perf_counter_ns()
        if i >= 100:
            rtt[i - 100] = (time.perf_counter_ns() - t0) / 1e3
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    med = float(np.median(rtt))
    return {'median_us': med, 'p99_us': float(np.percentile(rtt, 99)),
            'bound_rtf': 2000.0 / med}


def cmd_pub_count(node) -> int:
    """Publishers matched by the ping node's command subscription (the echo is up)."""
    return node.count_publishers('pp_cmd')


def wake_cost(rounds: int = 20000) -> dict:
    """Round trip [us] of one byte over a pair of pipes between two processes: both on CPU 0,
    and one on each CPU -- the price of waking a thread in another process here."""
    out = {}
    for name, (a, b) in (('same CPU', (0, 0)), ('across CPUs', (0, 1))):
        r1, w1 = os.pipe()
        r2, w2 = os.pipe()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - child
            try:
                os.sched_setaffinity(0, {b})
                for _ in range(rounds):
                    os.read(r1, 1)
                    os.write(w2, b'x')
            finally:
                os._exit(0)
        mask = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {a})
        try:
            for _ in range(100):  # warm up
                os.write(w1, b'x')
                os.read(r2, 1)
            t0 = time.perf_counter()
            for _ in range(rounds - 100):
                os.write(w1, b'x')
                os.read(r2, 1)
            out[name] = (time.perf_counter() - t0) / (rounds - 100) * 1e6
        finally:
            os.sched_setaffinity(0, mask)
            os.waitpid(pid, 0)
            for fd in (r1, w1, r2, w2):
                os.close(fd)
    return out



def _node_work(steps: int = 3000) -> dict:
    """Worker: arm_sim and smc_controller of paper 000 in this process, no peers: one lockstep
    step = decode a state, smc_controller._on_state, decode its command, arm_sim._on_command
    (integrate, publish); the node work of a step without DDS delivery [us per step]."""
    from tvsl_control.nodes import codecs, dds
    dds.apply_dds_profile()
    import rclpy
    rclpy.init(args=['--ros-args', '--params-file', str(PAPER000)])
    from tvsl_control.nodes.arm_sim import ArmSim
    from tvsl_control.nodes.smc_controller import SmcController
    ctl, sim = SmcController(), ArmSim()
    ctl._cmd_matched = True  # nobody subscribes here: answer anyway
    sim._published = True
    dec, enc = codecs.decoders(), codecs.encoders()
    last = {}

    class Tap:
        def __init__(self, pub, key):
            self.pub, self.key = pub, key

        def publish(self, msg):
            last[self.key] = enc.by_type[type(msg)](msg)
            self.pub.publish(last[self.key])

        def __getattr__(self, name):
            return getattr(self.pub, name)
    sim._pub = Tap(sim._pub, 'state')
    ctl._cmd_pub = Tap(ctl._cmd_pub, 'command')
    sim._publish()
    tc = ts = 0.0
    cpu = time.thread_time
    c0 = 0.0
    for i in range(steps + 200):
        if i == 200:
            c0 = cpu()
        t0 = time.perf_counter()
        ctl._on_state(dec.joint_state(last['state']))
        t1 = time.perf_counter()
        sim._on_command(dec.float64_array(last['command']))
        t2 = time.perf_counter()
        if i >= 200:
            tc += t1 - t0
            ts += t2 - t1
    # on-CPU time too: under load the wall time counts the waits for a CPU as well
    cpu_us = (cpu() - c0) / steps * 1e6
    ctl.destroy_node()
    sim.destroy_node()
    rclpy.try_shutdown()
    return {'controller_us': tc / steps * 1e6, 'sim_us': ts / steps * 1e6,
            'cpu_us': cpu_us}


def _publish_cost(role: str, n: int = 3000) -> dict:
    """Worker: how long `publish` of a JointState takes in this process (FastPublisher, raw
    bytes), with no reader and with one reader in another process (role 'reader' is that
    reader: a LeanExecutor taking everything)."""
    from tvsl_control.nodes import codecs, dds, executor
    dds.apply_dds_profile()
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node(f'pubcost_{role}')
    if role == 'reader':
        node.create_subscription(JointState, 'pubcost', lambda m: None, QoSProfile(depth=1))
        return _serve(executor.make_executor(node), 60.0)
    alone_pub = codecs.publisher(node.create_publisher(JointState, 'pubcost_alone',
                                                       QoSProfile(depth=100)))
    pub = codecs.publisher(node.create_publisher(JointState, 'pubcost',
                                                 QoSProfile(depth=100)))
    msg = JointState()
    msg.name = ['joint1', 'joint2']
    msg.position, msg.velocity, msg.effort = [1.0, 2.0], [0.0, 0.0], [0.0, 0.0]

    def timed(pub):
        d = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter_ns()
            pub.publish(msg)
            d[i] = time.perf_counter_ns() - t0
            t1 = time.perf_counter_ns()
            while time.perf_counter_ns() - t1 < 300_000:  # 0.3 ms apart, reader idle again
                pass
        return d / 1e3
    alone = timed(alone_pub)  # a topic nobody reads
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)
    remote = timed(pub)
    return {'no reader': float(np.median(alone)), 'one reader, another process':
            float(np.median(remote)), 'one reader p99': float(np.percentile(remote, 99))}


def publish_cost(workdir: Path) -> dict:
    env = node_env(domain_id(), True)
    reader = Proc(['-m', 'benchmarks.dds_figures', 'pubcost', 'reader'], env,
                  workdir / 'pubcost_reader.log')
    try:
        writer = Proc(['-m', 'benchmarks.dds_figures', 'pubcost', 'writer'], env,
                      workdir / 'pubcost_writer.log')
        writer.wait(120.0)
        return json.loads(writer.text().strip().splitlines()[-1])
    finally:
        reader.stop()


def node_work(workdir: Path) -> dict:
    env = node_env(domain_id(), True)
    p = Proc(['-m', 'benchmarks.dds_figures', 'nodework'], env, workdir / 'nodework.log')
    p.wait(120.0)
    return json.loads(p.text().strip().splitlines()[-1])


#: the wall-clock runs, alternating: (name, layout, lean, pinning)
LOCKSTEP_KINDS = (('processes', 'processes', True, None), ('composed', 'composed', True, None),
                  ('processes pinned', 'processes', True, PINNED),
                  ('default', 'processes', False, None),
                  ('rclpy events', 'processes', True, None),
                  ('rclpy single', 'processes', True, None))
#: The kinds spun by rclpy's own executors, everything else lean (nodes/executor.py): what the
#: lean loop buys, measured against the simplest alternative in the same run.
EXECUTOR_OF = {'rclpy events': 'events', 'rclpy single': 'single'}
WALL = 30.0  # s of wall clock per run, start-up included (the count)


def _budget_table(runs: list) -> str:
    keys = sorted({k for r in runs for k in r['budget'] if not k.startswith('_')})
    rows = {}
    for k in keys:
        vals = [r['budget'].get(k, 0.0) for r in runs]
        med = float(np.median(vals))
        if med >= 0.5:
            rows[k] = med
    wall = float(np.median([r['budget'].get('_wall_per_step_us', np.nan) for r in runs]))
    lines = ['| process / thread | on-CPU time per step [us] |', '|---|---|']
    lines += [f'| {k} | {v:.0f} |' for k, v in rows.items()]
    lines.append(f'| **all threads** | **{sum(rows.values()):.0f}** |')
    lines.append(f'| wall time per step | {wall:.0f} |')
    return '\n'.join(lines)


@figure('dds_lockstep', title='Lockstep through DDS: arm_sim + smc_controller + mcap_recorder',
        order=70, quick_note='quick mode: 1 run of each')
def lockstep_figure(ctx) -> Result:
    repeat = 1 if ctx.quick else 3
    wall = WALL  # the count also in quick mode: a shorter run is mostly start-up
    tmp = Path(ctx.tmpdir)
    runs = {k[0]: [] for k in LOCKSTEP_KINDS}
    load0 = _load()
    for i in range(repeat):
        for kind, layout, lean, cpus in LOCKSTEP_KINDS:
            r = run_wall(tmp / f'lockstep_{kind.replace(" ", "_")}_{i}', layout=layout,
                         wall=wall, lean=lean, cpus=cpus, executor=EXECUTOR_OF.get(kind))
            runs[kind].append(r)
            # every state and clock of the steps run, a reference and sliding record for each
            # answered one (SIGINT may come between a state and its answer)
            lost = sum(max(r['steps'] - c, 0) for t, c in r['recorded'].items()
                       if t not in ('/smc_controller/motion', '/effort_controller/commands'))
            ctx.log(f'  {kind:16s} {r["sim"]:.1f} s simulated in {wall:g} s: '
                    f'{r["rtf_wall"]:.2f}x (arm_sim from its first step {r["rtf"]:.2f}x, '
                    f'start-up {r["startup"]:.1f} s, load {os.getloadavg()[0]:.2f}), '
                    f'recorder short by {lost}')
    load1 = _load()

    def rtf(key, field='rtf_wall'):
        a = np.array([r[field] for r in runs[key]])
        # "p99" of a real-time factor: the slow tail, the 1st percentile of the factor
        return float(np.median(a)), float(np.percentile(a, 1))
    def pair_ratio(key):
        # the lean 3-process factor over `key`'s, run by run (taken in turn)
        a = np.array([r['rtf_wall'] for r in runs['processes']])
        b = np.array([max(r['rtf_wall'], 1e-9) for r in runs[key]])
        return float(np.median(a / b))

    def startup(key):
        return float(np.median([r['startup'] for r in runs[key]]))
    work = node_work(tmp)
    wake = wake_cost()
    pub = publish_cost(tmp)
    floor = pingpong(tmp)
    two, one = floor['two processes'], floor['one process']
    what = f'{wall:g} s wall clock incl. start-up, sim time / wall time'
    rows = [
        Row('DDS lockstep', f'3 processes with recorder, T = 2 ms, {what}', *rtf('processes'),
            'x', 'default rclpy executor, no tuning', *rtf('default'), '>= 10x real time',
            rtf('processes')[0] >= 10.0, samples=repeat),
        Row('DDS lockstep', 'composed: the 3 nodes in one process (tvsl_demo --compose), '
            'same count', *rtf('composed'), 'x', '3 processes (before), same run',
            *rtf('processes'), '>= 10x real time', rtf('composed')[0] >= 10.0,
            samples=repeat, note=f'from the first step: {rtf("composed", "rtf")[0]:.2f}x '
            f'(3 processes {rtf("processes", "rtf")[0]:.2f}x); start-up '
            f'{startup("composed"):.1f} s (3 processes {startup("processes"):.1f} s)'),
        Row('DDS lockstep', '3 processes, arm_sim + controller pinned to CPU 0, recorder to '
            'CPU 1', *rtf('processes pinned'), 'x', '3 processes unpinned', *rtf('processes'),
            '-', None, samples=repeat),
        Row('DDS lockstep', "3 processes spun by rclpy's EventsExecutor (the recorder by its "
            "SingleThreadedExecutor: raw subscriptions), everything else lean",
            *rtf('rclpy events'), 'x', 'lean loop (first row), same run', *rtf('processes'),
            '-', None, samples=repeat,
            note=f'lean / this per pair: median {pair_ratio("rclpy events"):.2f}'),
        Row('DDS lockstep', "3 processes spun by rclpy's SingleThreadedExecutor, everything "
            'else lean', *rtf('rclpy single'), 'x', 'lean loop (first row), same run',
            *rtf('processes'), '-', None, samples=repeat,
            note=f'lean / this per pair: median {pair_ratio("rclpy single"):.2f}'),
        Row('DDS lockstep', 'floor: 2 DDS hops, no work (JointState -> Float64MultiArray '
            'ping-pong), 2 processes: round trip', two['median_us'], two['p99_us'], 'us',
            'the same in one process', one['median_us'], one['p99_us'], '-', None,
            samples=3000, note=f'bound at T = 2 ms: {two["bound_rtf"]:.1f}x (2 processes), '
            f'{one["bound_rtf"]:.1f}x (one process)'),
    ]
    complete = all(all(c >= r['steps'] for c in r['recorded'].values() if c > 1)
                   for k in ('processes', 'composed') for r in runs[k])
    node_us = work['controller_us'] + work['sim_us']
    pinned = runs['processes pinned']
    pair = float(np.median([sum(v for k, v in r['budget'].items()
                                if k.startswith(('sim/', 'controller/'))) for r in pinned]))
    pwall = float(np.median([r['budget'].get('_wall_per_step_us', np.nan) for r in pinned]))
    per_step = {k: float(np.median([r['budget'].get('_wall_per_step_us', np.nan)
                                    for r in runs[k]])) for k in runs}
    details = LOCKSTEP_DETAILS.format(
        repeat=repeat, wall=wall, load0=load0, load1=load1,
        complete='yes' if complete else '**no**',
        b3=_budget_table(runs['processes']), bc=_budget_table(runs['composed']),
        bd=_budget_table(runs['default']), ctl=work['controller_us'], sim=work['sim_us'],
        node=node_us, node_cpu=work.get('cpu_us', float('nan')), same=wake['same CPU'],
        cross=wake['across CPUs'], pub0=pub['no reader'], pub1=pub['one reader, another process'],
        pub99=pub['one reader p99'], step3=per_step['processes'], stepc=per_step['composed'],
        r3=rtf('processes')[0], rc=rtf('composed')[0], rp=rtf('processes pinned')[0],
        rd=rtf('default')[0], re=rtf('rclpy events')[0], rs=rtf('rclpy single')[0], f3=rtf('processes', 'rtf')[0], fc=rtf('composed', 'rtf')[0],
        ratio=rtf('composed')[0] / max(rtf('processes')[0], 1e-9),
        s3=startup('processes'), sc=startup('composed'), pair=pair, pwall=pwall,
        pshare=100.0 * pair / max(pwall, 1e-9),
        pin_why=(PIN_NONE if not np.isfinite(pwall) else
                 PIN_BUSY if pair >= 0.8 * pwall else PIN_IDLE),
        two=two['median_us'], two99=two['p99_us'], twob=two['bound_rtf'],
        one=one['median_us'], one99=one['p99_us'], oneb=one['bound_rtf'],
        bound=1e6 * 0.002 / max(node_us, 1e-9))
    return Result(rows, details)


LOCKSTEP_DETAILS = """
Method: paper 000 as `make demo` runs it (config/paper000_tvsl.yaml: planar arm, law (5),
T = 2 ms, lockstep, publish_clock, the controller on sim time), counted as the issue counts
it: each run has {wall:g} s of wall clock from the start of its first process, start-up
included; arm_sim has no `duration` and gets SIGINT at the end; the figure is the simulated
time it reached over those {wall:g} s (arm_sim's own factor, from its first step to its last
answer, is in the note). Layouts, {repeat} run(s) of each, alternating: **3 processes**
(mcap_recorder with all five topics, smc_controller, then arm_sim with
`wait_for_subscribers: 2` once the recorder has subscribed to the controller's topics: what
`tvsl_demo` does), **composed** (the same three nodes in one process, `tvsl_demo --compose`,
tvsl_control/nodes/compose.py), 3 processes with arm_sim and smc_controller pinned to CPU 0
and the recorder to CPU 1 (`os.sched_setaffinity`), **default**
(`TVSL_EXECUTOR=default TVSL_DDS_PROFILE=system`: rclpy's executor and message conversion,
Fast DDS defaults, 3 processes), and the 3 processes spun by rclpy's own executors with
everything else lean (`TVSL_EXECUTOR=events`: EventsExecutor, the recorder keeping a
SingleThreadedExecutor, whose raw subscriptions EventsExecutor fails on; `TVSL_EXECUTOR=single`:
SingleThreadedExecutor): what the lean loop buys against the simplest alternative. Load average (1, 5, 15 min) at start / end: {load0} /
{load1} -- other work shares this machine's two cores, so the absolute factors are low and
only the ratios of runs taken in turn mean much. Every bag of the 3-process and composed runs
held every state, clock, reference and sliding message of the steps run: {complete}.

Medians: 3 processes {r3:.2f}x, composed {rc:.2f}x ({ratio:.2f} times the 3 processes in the
same run), pinned {rp:.2f}x, default {rd:.2f}x, rclpy's EventsExecutor {re:.2f}x,
SingleThreadedExecutor {rs:.2f}x. From arm_sim's first step (start-up not
counted): 3 processes {f3:.2f}x, composed {fc:.2f}x. Start-up (from the first process start to
arm_sim's first step): 3 processes {s3:.1f} s (three interpreters importing rclpy, numpy and
Pinocchio side by side, then the recorder's subscriptions and arm_sim's discovery of both
readers, one after the other), composed {sc:.1f} s (one interpreter; discovery inside one
participant).

The composed layout (tvsl_control/nodes/compose.py): the three nodes are built in one process
with one rclpy context, i.e. one DDS participant (rmw_fastrtps, Jazzy), and spun by one lean
loop over the three nodes' subscriptions, timers and services
(tvsl_control/nodes/executor.py). Fast DDS hands a sample to a reader of the same process
in the writer's thread (`IntraprocessDelivery`, FULL by default in Fast DDS 2.x:
`LibrarySettingsAttributes::intraprocess_delivery = INTRAPROCESS_FULL`; rclpy 7.1.6 ships
Fast DDS 2.14.5), so arm_sim's `publish` puts the state in the controller's and the
recorder's histories, and the loop takes it in its next pass; the loop tries every
subscription again after a callback ran (the controller's command is taken by arm_sim in the
same pass) and takes again before it builds a wait set while messages keep coming (rcl_wait
is ~40-60 us of the step here), with a full pass for timers and services at least every 5 ms.
No thread is woken on the critical path. The nodes stay separate Node objects with their own
parameters and services (test/test_compose.py sets parameters through the set_parameters
service), and the bag is the three-process bag byte for byte (same messages, same stamps,
same data, read back with the mcap library).

Where the time goes. On-CPU time per step of every thread (/proc/PID/task/TID/schedstat,
sampled every 20 ms, over the middle 80 % of the steps; medians over the runs); under load
these are inflated too (a thread that shares its core with others runs slower), compare
them with the node work measured in the same run below.

3 processes:

{b3}

Composed (one process):

{bc}

Default (before, 3 processes):

{bd}

The floor: two DDS hops and nothing else, a JointState answered by a Float64MultiArray and
the next JointState sent on the answer, with the nodes' QoS (best-effort state, reliable
command), codecs and lean loop (`dds_figures pingpong`): between two processes a round trip
takes {two:.0f} us (p99 {two99:.0f} us), a bound of {twob:.1f}x at T = 2 ms with no work at
all; between two nodes of one process {one:.0f} us (p99 {one99:.0f} us), {oneb:.1f}x. Waking a
thread of another process is a pipe round trip of {same:.1f} us when both sit on one CPU and
{cross:.1f} us across the two CPUs; `publish` of a JointState takes {pub0:.1f} us with no
reader and {pub1:.1f} us (p99 {pub99:.0f} us) with one reader in another process.

The node work of a step alone -- the same two callbacks called in one process with no DDS
peer (`dds_figures nodework`) -- is {node:.0f} us of wall time (on-CPU {node_cpu:.0f} us;
smc_controller {ctl:.0f} us: decode, law (5), three publishes; arm_sim {sim:.0f} us: the RK4
plant with 4 sub-steps and Pinocchio, two publishes): a bound of {bound:.1f}x with zero-cost
messaging, in this run's conditions. Wall time per step: 3 processes {step3:.0f} us, composed
{stepc:.0f} us. What is left between the composed step and the node work is the in-process
delivery (a publish with a reader in the process ~8-12 us, a take ~9 us, eight deliveries per
step with the recorder and the controller's /clock) and the recorder's writer thread, which
shares the GIL with the loop.

Pinning the lockstep pair to one CPU: in the pinned runs the threads of arm_sim and
smc_controller were on CPU 0 for {pair:.0f} us per step, of {pwall:.0f} us of wall time per
step ({pshare:.0f} %). {pin_why}
"""

PIN_BUSY = (
    'The step is CPU work on its critical path (the two main loops: wait sets, takes, the '
    'callbacks, publishes into another process; their listener threads), done one after the '
    'other in lockstep: one CPU for both is about as busy as the step is long, and the '
    'cross-CPU wake-ups pinning saves (tens of us, two per step) are a small part of the step.')
PIN_NONE = 'The pinned runs did not step within their budget (start-up took it): no figure.'
PIN_IDLE = (
    'CPU 0 was idle for a good part of each step: the pair waited for something other than '
    'its own CPU work (other work on the machine, the recorder on CPU 1; not broken down '
    'further here).')
