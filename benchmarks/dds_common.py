"""What the DDS figures share: the nodes as child processes on loopback, their environment, the
per-thread CPU sampler, and the parsers of the nodes' summary lines (dds_lockstep,
dds_realtime, dds_recorder use them; the CLI is dds_figures)."""
from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PAPER000 = REPO / 'config' / 'paper000_tvsl.yaml'
_domains = itertools.count()
#: the chain (arm_sim, smc_controller) on one CPU, the recorder on the other
PINNED = {'sim': {0}, 'controller': {0}, 'recorder': {1}}
#: what smc_controller logs once active (autostart): it answers the first joint_states
CONTROLLER_READY = 'active: the motion starts at the next joint_states'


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

    def __init__(self, args: list, env: dict, log: Path, cpus=None, limit: float | None = None):
        """`limit` [s]: the child runs under ``timeout`` (SIGINT at `limit`, SIGKILL 10 s
        later), so that a real-time child ends even if this process dies."""
        self.log = log
        self._fh = open(log, 'w')
        pre = None if cpus is None else (lambda: os.sched_setaffinity(0, cpus))
        prefix = [] if limit is None else ['timeout', '-s', 'INT', '-k', '10', f'{limit:.0f}']
        self.p = subprocess.Popen([*prefix, sys.executable, *args], env=env, stdout=self._fh,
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
        try:
            pid, status, ru = os.wait4(self.p.pid, flags)
        except ChildProcessError:  # reaped already by Popen.poll (_wait_for_text): no rusage
            self.rc = self.p.returncode
            self._fh.close()
            return True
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


def _node(name: str, *ros_args: str, env: dict, log: Path, cpus=None,
          limit: float | None = None) -> Proc:
    return Proc(['-m', f'tvsl_control.nodes.{name}', '--ros-args', *ros_args], env, log, cpus,
                limit)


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


def _load() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())

