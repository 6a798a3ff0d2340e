"""Figures through DDS: the node pipeline as separate processes on this machine's loopback.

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

    python -m tvsl_control.bench.dds_figures lockstep [--recorder] [--default] [--duration S]
    python -m tvsl_control.bench.dds_figures realtime [--rate HZ] [--default] [--duration S]
    python -m tvsl_control.bench.dds_figures recorder [--rate HZ] [--default] [--count N]
    python -m tvsl_control.bench.dds_figures publish RATE COUNT   # the 5 kHz source
    python -m tvsl_control.bench.dds_figures nodework | wakecost | pubcost reader|writer
    python -m tvsl_control.bench.dds_figures update [--quick]     # only these figures, spliced
                                                                  # into BENCHMARKS.md
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .harness import Result, Row, figure, median_p99

REPO = Path(__file__).resolve().parents[2]
PAPER000 = REPO / 'config' / 'paper000_tvsl.yaml'
_domains = itertools.count()
#: the chain (arm_sim, smc_controller) on one CPU, the recorder on the other
PINNED = {'sim': {0}, 'controller': {0}, 'recorder': {1}}


# ================================================================ processes

def domain_id() -> int:
    """A domain of this run's own (pid-based, as the tests' conftest; 101..199 there are none)."""
    return 101 + (os.getpid() * 7 + next(_domains)) % 99


def node_env(domain: int, lean: bool = True, **extra) -> dict:
    env = dict(os.environ)
    for key in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'TVSL_EXECUTOR', 'TVSL_DDS_PROFILE',
                'TVSL_TIMING_FILE'):
        env.pop(key, None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    # lean: the nodes as measured, with the loopback profile; default: Fast DDS defaults
    env['TVSL_DDS_PROFILE'] = 'loopback' if lean else 'system'
    if not lean:
        env['TVSL_EXECUTOR'] = 'default'
    env.update({k: str(v) for k, v in extra.items()})
    return env


class Proc:
    """A child process with its output in a file; `wait` returns rusage CPU seconds too."""

    def __init__(self, args: list, env: dict, log: Path, cpus=None):
        self.log = log
        self._fh = open(log, 'w')
        pre = None if cpus is None else (lambda: os.sched_setaffinity(0, cpus))
        self.p = subprocess.Popen([sys.executable, *args], env=env, stdout=self._fh,
                                  stderr=subprocess.STDOUT, cwd=REPO, preexec_fn=pre)
        self.cpu = None
        self.rc = None

    def text(self) -> str:
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text(errors='replace')

    def wait(self, timeout: float) -> int:
        """Until the process ends by itself (TimeoutError after `timeout` s)."""
        deadline = time.monotonic() + timeout
        while not self._reaped(os.WNOHANG):
            if time.monotonic() > deadline:
                raise TimeoutError(f'{self.p.args} did not finish in {timeout:g} s')
            time.sleep(0.02)
        return self.rc

    def _reaped(self, flags: int) -> bool:
        if self.rc is not None:
            return True
        pid, status, ru = os.wait4(self.p.pid, flags)
        if not pid:
            return False
        self.cpu = ru.ru_utime + ru.ru_stime
        self.rc = self.p.returncode = os.waitstatus_to_exitcode(status)
        self._fh.close()
        return True

    def stop(self, timeout: float = 15.0) -> int:
        """SIGINT (the nodes finish cleanly), then SIGKILL after `timeout`."""
        if self._reaped(os.WNOHANG):
            return self.rc
        self.p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        while not self._reaped(os.WNOHANG):
            if time.monotonic() > deadline:
                self.p.kill()
                self._reaped(0)
                break
            time.sleep(0.02)
        return self.rc


def _node(name: str, *ros_args: str, env: dict, log: Path, cpus=None) -> Proc:
    return Proc(['-m', f'tvsl_control.nodes.{name}', '--ros-args', *ros_args], env, log, cpus)


def _wait_for_text(proc: Proc, patterns, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while True:
        text = proc.text()
        if all(p in text for p in patterns):
            return
        if proc.p.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f'{what} (log {proc.log}):\n{text[-2000:]}')
        time.sleep(0.02)


class CpuSampler:
    """On-CPU time of every thread of some processes (/proc/PID/task/TID/schedstat, ns), sampled
    every `period` s on the monotonic clock, so that a window of a run can be cut out later."""

    def __init__(self, procs: dict, period: float = 0.02):
        import threading
        self.procs = procs  # role -> Proc
        self.period = period
        self.samples = []  # (t_ns, {(role, group): ns})
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def _group(pid: int, tid: str, comm: str) -> str:
        if int(tid) == pid:
            return 'main'
        return re.sub(r'[.\d]+$', '', comm) or comm

    def _sample(self) -> None:
        now = time.monotonic_ns()
        acc = {}
        for role, proc in list(self.procs.items()):
            pid = proc.p.pid
            try:
                tids = os.listdir(f'/proc/{pid}/task')
            except OSError:
                continue
            for tid in tids:
                try:
                    ns = int(open(f'/proc/{pid}/task/{tid}/schedstat').read().split()[0])
                    comm = open(f'/proc/{pid}/task/{tid}/comm').read().strip()
                except (OSError, ValueError, IndexError):
                    continue
                key = (role, self._group(pid, tid, comm))
                acc[key] = acc.get(key, 0) + ns
        self.samples.append((now, acc))

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._sample()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def window(self, t0_ns: int, t1_ns: int) -> dict:
        """{(role, group): on-CPU ns} between the samples nearest to t0 and t1 (threads that
        ended inside the window are left out)."""
        if len(self.samples) < 2:
            return {}
        ts = np.array([t for t, _ in self.samples])
        i0 = int(np.clip(np.searchsorted(ts, t0_ns), 0, len(ts) - 1))
        i1 = int(np.clip(np.searchsorted(ts, t1_ns), 0, len(ts) - 1))
        a, b = self.samples[i0][1], self.samples[i1][1]
        out = {k: b[k] - a[k] for k in b if k in a}
        return {'_span_ns': int(ts[i1] - ts[i0]), **out}


def cpu_budget(sampler: CpuSampler, published_ns: np.ndarray) -> dict:
    """On-CPU time per step [us] of every (process, thread group) over the middle 80 % of the
    steps (the state publications of arm_sim), and the wall time per step there."""
    n = len(published_ns)
    if n < 20:
        return {}
    k0, k1 = int(0.1 * n), int(0.9 * n)
    w = sampler.window(int(published_ns[k0]), int(published_ns[k1]))
    if not w:
        return {}
    span = w.pop('_span_ns')
    # steps inside the sampled span (the samples are 20 ms apart, not at the publications)
    t_a = published_ns[k0] + 0.0
    steps = max(int(np.sum((published_ns >= t_a) & (published_ns < t_a + span))), 1)
    out = {f'{role}/{group}': ns / steps / 1e3 for (role, group), ns in sorted(w.items())}
    out['_wall_per_step_us'] = span / steps / 1e3
    return out


_SUMMARY = re.compile(r'(\d+) steps, sim time ([\d.]+) s, wall time ([\d.]+) s, '
                      r'real-time factor ([\d.]+)')


def sim_summary(text: str) -> dict:
    m = _SUMMARY.search(text)
    if not m:
        raise RuntimeError(f'no arm_sim summary in:\n{text[-2000:]}')
    out = {'steps': int(m.group(1)), 'sim': float(m.group(2)), 'wall': float(m.group(3)),
           'rtf': float(m.group(4))}
    for key, pat in (('rate', r'achieved rate ([\d.]+) Hz'),
                     ('late_worst_ms', r'worst ([\d.]+) ms'),
                     ('stale', r'(\d+) steps without a fresh command'),
                     ('resends', r'(\d+) re-sends')):
        mm = re.search(pat, text)
        if mm:
            out[key] = float(mm.group(1))
    return out


def recorder_counts(text: str) -> dict:
    """{topic: count} from the recorder's 'wrote N messages to ...: /topic N [type], ...'."""
    line = next((ln for ln in text.splitlines() if 'wrote ' in ln and ' messages to ' in ln),
                None)
    if line is None:
        raise RuntimeError(f'no recorder summary in:\n{text[-2000:]}')
    return {m.group(1): int(m.group(2)) for m in re.finditer(r'(/\S+) (\d+) \[', line)}


# ================================================================ 1. lockstep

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
            _wait_for_text(procs['controller'], ['waiting for joint_states'], 60.0,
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


# ================================================================ 2. real time

def run_realtime(workdir: Path, *, lean: bool, rate: float, duration: float,
                 law: str = 'tvsl', cpus: dict | None = None) -> dict:
    """arm_sim in real time at `rate` Hz and smc_controller, `duration` s: late commands and
    the state-to-command latency measured inside arm_sim (TVSL_TIMING_FILE). The controller's
    state_timeout is 1000 periods: a stall of the machine must not turn the latency run into a
    fault-handling run (zero torque, a new motion)."""
    workdir.mkdir(parents=True, exist_ok=True)
    timing = workdir / 'timing.npz'
    env = node_env(domain_id(), lean)
    cpus = cpus or {}
    T = 1.0 / rate
    common = ['--params-file', str(PAPER000), '-p', f'sample_time:={T!r}']
    procs = {}
    try:
        procs['controller'] = _node('smc_controller', *common, '-p', f'law:={law}', '-p',
                                    'use_sim_time:=false', '-p', 'state_timeout:=1000', env=env,
                                    log=workdir / 'controller.log', cpus=cpus.get('controller'))
        _wait_for_text(procs['controller'], ['waiting for joint_states'], 60.0,
                       'the controller did not start')
        procs['sim'] = _node('arm_sim', *common, '-p', 'lockstep:=false', '-p',
                             'publish_clock:=false', '-p', f'duration:={duration}',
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


# ================================================================ 3. recorder at 5 kHz

def run_recorder(workdir: Path, *, lean: bool, rate: float, count: int) -> dict:
    """mcap_recorder recording /joint_states from a publisher at `rate` Hz: sent vs recorded,
    and the bag read back (every message, in order)."""
    from ..bag.reader import read_bag
    workdir.mkdir(parents=True, exist_ok=True)
    env = node_env(domain_id(), lean)
    bag = workdir / 'bag'
    procs = {}
    try:
        procs['recorder'] = _node('mcap_recorder', '-p', f'output:={bag}', '-p',
                                  'topics:=[joint_states]', env=env, log=workdir / 'recorder.log')
        _wait_for_text(procs['recorder'], ['recording into'], 60.0, 'the recorder did not start')
        procs['source'] = Proc(['-m', 'tvsl_control.bench.dds_figures', 'publish', str(rate),
                                str(count), '--wait-log', str(workdir / 'recorder.log')],
                               env, workdir / 'source.log')
        procs['source'].wait(120.0 + 3 * count / rate)
        source = json.loads(procs['source'].text().strip().splitlines()[-1])
        time.sleep(0.5)
    finally:
        for name in ('source', 'recorder'):
            if name in procs:
                procs[name].stop()
    counts = recorder_counts(procs['recorder'].text())
    with read_bag(bag) as b:
        js = b.joint_states('/joint_states')
        seq = js.position[:, 0].astype(np.int64) if len(js) else np.zeros(0, np.int64)
    in_order = bool(len(seq) == count and np.array_equal(seq, np.arange(count)))
    return {'sent': source['sent'], 'rate': source['rate'], 'recorded': counts.get(
        '/joint_states', 0), 'in_bag': int(len(seq)), 'complete_in_order': in_order,
        'cpu': {k: p.cpu for k, p in procs.items()}}


def _publish(rate: float, count: int, wait_log: str | None) -> int:
    """The 5 kHz source: JointState i with position[0] = i on an absolute schedule."""
    from tvsl_control.nodes import codecs, dds
    dds.apply_dds_profile()
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('bench_source')
    # the depth of arm_sim's publishers; a reader that falls 100 messages behind loses some
    pub = codecs.publisher(node.create_publisher(JointState, 'joint_states',
                                                 QoSProfile(depth=100)))
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < 1 or (
            wait_log and 'subscribed to /joint_states' not in Path(wait_log).read_text()):
        if time.monotonic() > deadline:
            raise SystemExit('the recorder never subscribed')
        time.sleep(0.02)
    time.sleep(0.3)
    msg = JointState()
    msg.name = ['joint1', 'joint2', 'joint3']
    msg.velocity = [0.0, 0.0, 0.0]
    msg.effort = [0.0, 0.0, 0.0]
    period = 1.0 / rate
    t0 = time.monotonic()
    for i in range(count):
        target = t0 + i * period
        while True:
            now = time.monotonic()
            if now >= target:
                break
            if target - now > 3e-4:
                time.sleep(target - now - 2e-4)
        ns = int(i * period * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.position = [float(i), 0.0, 0.0]
        pub.publish(msg)
    elapsed = time.monotonic() - t0
    try:
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    except Exception:  # noqa: BLE001
        pass
    print(json.dumps({'sent': count, 'seconds': elapsed,
                      'rate': (count - 1) / elapsed if elapsed > 0 else 0.0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ================================================================ figures

def _load() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


# ================================================================ probes (the "why")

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
    for i in range(steps + 200):
        t0 = time.perf_counter()
        ctl._on_state(dec.joint_state(last['state']))
        t1 = time.perf_counter()
        sim._on_command(dec.float64_array(last['command']))
        t2 = time.perf_counter()
        if i >= 200:
            tc += t1 - t0
            ts += t2 - t1
    ctl.destroy_node()
    sim.destroy_node()
    rclpy.try_shutdown()
    return {'controller_us': tc / steps * 1e6, 'sim_us': ts / steps * 1e6}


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
        ex = executor.make_executor(node)
        end = time.monotonic() + 60.0
        try:
            while time.monotonic() < end and rclpy.ok():
                ex.spin_once(0.1)
        except Exception:  # noqa: BLE001 -- stopped by SIGINT/shutdown
            pass
        return {}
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
    reader = Proc(['-m', 'tvsl_control.bench.dds_figures', 'pubcost', 'reader'], env,
                  workdir / 'pubcost_reader.log')
    try:
        writer = Proc(['-m', 'tvsl_control.bench.dds_figures', 'pubcost', 'writer'], env,
                      workdir / 'pubcost_writer.log')
        writer.wait(120.0)
        return json.loads(writer.text().strip().splitlines()[-1])
    finally:
        reader.stop()


def node_work(workdir: Path) -> dict:
    env = node_env(domain_id(), True)
    p = Proc(['-m', 'tvsl_control.bench.dds_figures', 'nodework'], env, workdir / 'nodework.log')
    p.wait(120.0)
    return json.loads(p.text().strip().splitlines()[-1])


# ================================================================ figures

LOCKSTEP_KINDS = (('lean', True, None), ('default', True, None), ('lean', False, None),
                  ('default', False, None), ('lean pinned', True, PINNED))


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
        order=70, quick_note='quick mode: 2 runs of each')
def lockstep_figure(ctx) -> Result:
    repeat = 2 if ctx.quick else 5
    tmp = Path(ctx.tmpdir)
    runs = {k[0] + ('' if k[1] else ' 2p'): [] for k in LOCKSTEP_KINDS}
    load0 = _load()
    for i in range(repeat):
        for kind, rec, cpus in LOCKSTEP_KINDS:
            key = kind + ('' if rec else ' 2p')
            r = run_lockstep(tmp / f'lockstep_{key.replace(" ", "_")}_{i}',
                             lean=kind.startswith('lean'), recorder=rec, cpus=cpus)
            runs[key].append(r)
            lost = '' if not rec else (', recorder lost ' + str(sum(
                r['steps'] + 1 - c for c in r['recorded'].values())) + ' messages')
            ctx.log(f'  {key:14s} real-time factor {r["rtf"]:.2f} '
                    f'(load {os.getloadavg()[0]:.2f}){lost}')
    load1 = _load()

    def rtf(key):
        a = np.array([r['rtf'] for r in runs[key]])
        # "p99" of a real-time factor: the slow tail, the 1st percentile of the factor
        return float(np.median(a)), float(np.percentile(a, 1))
    rows = [
        Row('DDS lockstep', '3 processes with recorder, T = 2 ms: real-time factor '
            '(p99 column: slowest 1 %)', *rtf('lean'), 'x', 'default rclpy executor, no tuning',
            *rtf('default'), '>= 10x real time', rtf('lean')[0] >= 10.0, samples=repeat),
        Row('DDS lockstep', 'the same, arm_sim + controller pinned to CPU 0, recorder to CPU 1',
            *rtf('lean pinned'), 'x', 'default rclpy executor, no tuning', *rtf('default'),
            '>= 10x real time', rtf('lean pinned')[0] >= 10.0, samples=repeat),
        Row('DDS lockstep', '2 processes (no recorder), T = 2 ms: real-time factor',
            *rtf('lean 2p'), 'x', 'default rclpy executor, no tuning', *rtf('default 2p'), '-',
            None, samples=repeat),
    ]
    complete = all(len(r['recorded']) == 5 and all(c == r['steps'] + 1
                                                   for c in r['recorded'].values())
                   for k in ('lean', 'lean pinned') for r in runs[k])
    work = node_work(tmp)
    wake = wake_cost()
    pub = publish_cost(tmp)
    lean3 = runs['lean']
    per_step = float(np.median([r['budget']['_wall_per_step_us'] for r in lean3]))
    details = LOCKSTEP_DETAILS.format(
        repeat=repeat, load0=load0, load1=load1, complete='yes' if complete else '**no**',
        b3=_budget_table(lean3), b2=_budget_table(runs['lean 2p']),
        bd=_budget_table(runs['default']), ctl=work['controller_us'], sim=work['sim_us'],
        node=work['controller_us'] + work['sim_us'], same=wake['same CPU'],
        cross=wake['across CPUs'], pub0=pub['no reader'], pub1=pub['one reader, another process'],
        pub99=pub['one reader p99'], per_step=per_step,
        rtf_lean=rtf('lean')[0], rtf_default=rtf('default')[0], rtf2=rtf('lean 2p')[0],
        rtf2d=rtf('default 2p')[0], rtfp=rtf('lean pinned')[0],
        ratio=rtf('lean')[0] / max(rtf('default')[0], 1e-9),
        simshare=100.0 * work['sim_us'] / max(work['controller_us'] + work['sim_us'], 1e-9),
        bound=1e6 * 0.002 / max(work['controller_us'] + work['sim_us'], 1e-9))
    return Result(rows, details)


def _pct(r: dict) -> float:
    return 100.0 * r['stale'] / max(r['states_after_first_command'], 1)


REALTIME_KINDS = (('lean', 1000.0), ('lean', 500.0), ('default', 1000.0))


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
                                     lean=kind == 'lean', rate=rate, duration=duration)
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
    l1k, l500, d1k = (runs[k] for k in REALTIME_KINDS)
    rows = [
        Row('DDS real time', f'1 kHz, {duration:g} s, 2 processes: late commands [%] '
            '(median, p99 over runs)', *late(l1k), '%', 'the same at 500 Hz', *late(l500),
            '< 0.1 %', late(l1k)[0] < 0.1, samples=len(l1k)),
        Row('DDS real time', '1 kHz: state-to-command latency (all states of all runs)',
            *lat(l1k), 'us', 'the same at 500 Hz', *lat(l500), 'p99 < 0.5 ms',
            lat(l1k)[1] < 500.0, samples=sum(len(r['latency_s']) for r in l1k)),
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
                                      jsec=jit['n'] / 1000.0)
    return Result(rows, details)


@figure('dds_recorder', title='mcap_recorder at 5 kHz JointState', order=72,
        quick_note='quick mode: 2 s of messages, 1 run of each')
def recorder_figure(ctx) -> Result:
    repeat = 1 if ctx.quick else 3
    rate = 5000.0
    count = int(rate * (2.0 if ctx.quick else 10.0))
    tmp = Path(ctx.tmpdir)
    runs = {'lean': [], 'default': []}
    load0 = _load()
    for i in range(repeat):
        for kind in runs:
            r = run_recorder(tmp / f'rec_{kind}_{i}', lean=kind == 'lean', rate=rate, count=count)
            runs[kind].append(r)
            ctx.log(f'  {kind:7s}: sent {r["sent"]} at {r["rate"]:.0f} Hz, in the bag '
                    f'{r["in_bag"]} (complete and in order: {r["complete_in_order"]}); recorder '
                    f'CPU {r["cpu"]["recorder"]:.2f} s (load {os.getloadavg()[0]:.2f})')

    def lost(rs):
        a = np.array([100.0 * (r['sent'] - r['in_bag']) / r['sent'] for r in rs])
        return float(np.median(a)), float(np.percentile(a, 99))

    def cpu(rs):
        a = np.array([1e6 * (r['cpu']['recorder'] or 0.0) / r['sent'] for r in rs])
        return float(np.median(a)), float(np.percentile(a, 99))
    ok = all(r['complete_in_order'] for r in runs['lean'])
    rows = [
        Row('DDS recorder', f'5 kHz JointState, {count} messages: lost [% of sent]',
            *lost(runs['lean']), '%', 'default rclpy executor, no tuning',
            *lost(runs['default']), 'no drop', ok, samples=repeat,
            note='every message in the bag, in order' if ok else ''),
        Row('DDS recorder', 'recorder process CPU per message (start-up included)',
            *cpu(runs['lean']), 'us', 'default rclpy executor, no tuning', *cpu(runs['default']),
            '-', None, samples=repeat),
    ]
    lines = ['| run | sent | publish rate | recorded | in the bag, in order | recorder CPU '
             '[s] |', '|---|---|---|---|---|---|']
    for kind, rs in runs.items():
        for r in rs:
            c = r['cpu']['recorder'] or 0.0
            lines.append(f'| {kind} | {r["sent"]} | {r["rate"]:.0f} Hz | {r["recorded"]} | '
                         f'{r["in_bag"]}, {"yes" if r["complete_in_order"] else "no"} | '
                         f'{c:.2f} |')
    details = RECORDER_DETAILS.format(count=count, repeat=repeat, load0=load0, load1=_load(),
                                      table='\n'.join(lines))
    return Result(rows, details)


LOCKSTEP_DETAILS = """
Method: paper 000 as `make demo` runs it (config/paper000_tvsl.yaml: planar arm, law (5),
T = 2 ms, lockstep, publish_clock, the controller on sim time), 6 s simulated (3000 steps), as
three processes: mcap_recorder (all five topics), smc_controller, and arm_sim with
`wait_for_subscribers: 2`, started once the recorder has subscribed to the controller's
topics. The figure is arm_sim's own real-time factor (simulated time over the wall time from
its first step to the last answer). {repeat} runs of each kind, the kinds alternating: lean
(the nodes as shipped), default (`TVSL_EXECUTOR=default TVSL_DDS_PROFILE=system`: rclpy's
SingleThreadedExecutor and message conversion, Fast DDS defaults -- the nodes before this
change), lean with arm_sim and smc_controller pinned to CPU 0 and the recorder to CPU 1
(`os.sched_setaffinity`, what `taskset` does), and the first two without the recorder. Load
average (1, 5, 15 min) at start / end: {load0} / {load1} -- other work on this machine shares
its two cores. Every lean run's bag held all 3001 messages of each of the 5 topics:
{complete}.

Medians: lean {rtf_lean:.2f}x, default {rtf_default:.2f}x with the recorder
({ratio:.1f} times the default); lean pinned {rtfp:.2f}x; two processes lean {rtf2:.2f}x, default
{rtf2d:.2f}x.

What was changed (tvsl_control/nodes/executor.py and codecs.py, fastdds.xml, the nodes'
`main`):

* a lean spin loop instead of rclpy's executor: one wait set over the data subscriptions, the
  timers and the services; ready subscriptions drained with `take` until empty, timers called
  directly; rclpy's executor runs only when a service request (a parameter change) is ready,
  and once a second for QoS events. rclpy's executor rebuilt a wait set over every entity of
  the node (7 parameter and type-description services, event handlers, timers) and made a
  task per callback: about 0.5 ms per call here, three or more calls per step.
* serialized messages both ways: a `struct` layout per message shape instead of rclpy's
  conversion (a JointState: 3 us to decode instead of 17, 1 us to encode instead of 6), each
  layout proven once against rclpy's deserializer.
* the recorder takes raw messages in batches (after a wake-up it lets 1 ms of messages
  gather) and hands them to a writer thread: a slow fsync in the bag writer no longer stops the
  takes (under load that overflowed the readers' histories and lost thousands of messages).
* Fast DDS profile: loopback-only UDP + shared memory, no heartbeat piggy-backed on every
  sample (each one had every reliable reader answer with an ACKNACK), NACK suppression 10 ms
  (with 0 every sample woke the writer's event thread once per reliable reader), participant
  announcements every 0.25 s; smc_controller's joint_states subscription best effort (a lost
  state is re-sent by arm_sim; arm_sim's command subscription stays reliable). Synchronous
  publishing was already rmw_fastrtps's default.

Where the time goes. On-CPU time per step of every thread (from /proc/PID/task/TID/schedstat,
sampled every 20 ms, over the middle 80 % of the steps; medians over the lean runs), three
processes:

{b3}

Two processes (no recorder):

{b2}

Three processes, default (before):

{bd}

What stands in the way of 10x (200 us per step): the node work of a step alone -- the same
two callbacks called in one process with no DDS peer (`dds_figures nodework`) -- is
{node:.0f} us (smc_controller {ctl:.0f} us: decode, law (5), three publishes; arm_sim {sim:.0f}
us: the RK4 plant with 4 sub-steps and Pinocchio, two publishes), a bound of {bound:.1f}x with
zero-cost messaging. Each message that reaches a thread in another process costs far more
here: waking a thread of another process is a pipe round trip of {same:.1f} us when both sit
on one CPU and {cross:.1f} us across the two CPUs of this virtual machine (an inter-processor
interrupt to a sleeping vCPU); `publish` of a JointState takes {pub0:.1f} us with no reader and
{pub1:.1f} us (p99 {pub99:.0f} us) with one reader in another process (the shared-memory push
and the wake-up of its listener). A lockstep step needs at least two such wake-ups on its
critical path (state to the controller, command back) plus the recorder's five deliveries,
and every delivered message then costs a listener-thread pass and a take in the receiver. The
lean run spends about {per_step:.0f} us of wall time per step; more than half of it is DDS
delivery, which neither rclpy nor this package controls. Meeting 10x would need the plant step
and the law in compiled code (arm_sim's step, mostly the integrator, is {simshare:.0f} % of the
node work) and either the
three nodes in one process (intra-process delivery, no wake-ups) or a transport that polls
instead of waking; on this machine the processes also share two vCPUs with whatever else runs.
Polling in the lean loop was tried and not kept (zero-timeout waits with `sched_yield` for up
to 1 ms before a blocking wait, which saves the main thread's wake-up after the DDS listener
thread's; 3 interleaved runs each on 2026-12-12 with other work loading the machine): two
processes 4.4-4.9x without, 2.8-7.9x with; three processes 1.7-3.9x without, 1.4-2.1x with.
The polling nodes take the vCPUs that the recorder and the DDS listener threads need.
"""

REALTIME_DETAILS = """
Method: arm_sim in real time (`lockstep: false`, absolute deadlines) and smc_controller
(law (5), paper 000's set-point, `use_sim_time: false`, `state_timeout: 1000`), two
processes, {duration:g} s,
sample_time 1 ms and 2 ms, {repeat} run(s) of each lean rate (alternating) and one of the
default nodes at 1 kHz. arm_sim records when it publishes each state and when each command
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
thread and its spin loop, arm_sim's listener thread and its spin loop), and it has only about
0.6 ms to spare after its ~0.3 ms median: five threads that each miss by that much a few
hundredths of a percent of the time give a few tenths of a percent of late commands, what the
lean runs show on a quiet machine; any other work on the two vCPUs (the load column) adds to
it. At 500 Hz the margin is 1.6 ms and the same hiccups cost far fewer steps. The p99 latency
target is missed for the same reasons: about 0.3 ms of the 0.5 ms go to the two deliveries
and the callback before any hiccup. What would be needed: the controller and arm_sim in one
process (no deliveries between processes), or a core each, reserved (isolcpus) and polled,
which a 2-vCPU machine shared with other work cannot give.
"""

RECORDER_DETAILS = """
Method: a source process publishes sensor_msgs/JointState (3 joints, position[0] = i) on
/joint_states at 5 kHz on an absolute schedule (reliable, depth 100 as arm_sim's publishers),
{count} messages, once mcap_recorder has subscribed; the recorder (`topics: [joint_states]`)
is stopped with SIGINT after the source is done, and the bag is read back with this package's
reader: lost = sent minus messages in the bag; "in order" = position[0] is 0, 1, ..., N-1.
{repeat} run(s) of each, alternating. Load average at start / end: {load0} / {load1}.

{table}
"""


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
                             command='tvsl_control.bench.dds_figures update')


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
