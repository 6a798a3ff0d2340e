"""Real-time scheduling of a node's process, as ros2_control_node asks for it.

Parameters (core/param_spec.SCHEDULING_PARAMS; ros2_control_node's names and meaning):

``thread_priority`` (int, 0-99)
    0: the ordinary scheduler (SCHED_OTHER). 1-99: SCHED_FIFO at that priority for *every*
    thread of the process. ros2_control_node raises only its update thread; here the loop is
    a Python callback that Fast DDS's receive threads feed, so those threads need it as much:
    the policy is set on every thread that exists (``/proc/self/task``) before ``rclpy.init``,
    and the threads created after it (Fast DDS's, the executor's, arm_sim's stepping thread,
    smc_controller's design worker) inherit it.
``lock_memory`` (bool)
    ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault on the loop. Asked only where the
    memlock limit is unlimited or the process has CAP_IPC_LOCK: with a finite limit, MCL_FUTURE
    would make a later allocation beyond it fail (a MemoryError in the loop) instead of paging.
``cpu_affinity`` (int[])
    ``sched_setaffinity`` of every thread to those CPUs; empty: any.
``cpu_dma_latency`` (int, us; not one of ros2_control_node's)
    -1: not asked. N >= 0: the Linux PM QoS request cyclictest makes, N written to
    ``/dev/cpu_dma_latency`` and the file held open while the process lives: no CPU enters an
    idle state whose exit latency exceeds N us. What it buys is a prompt wake-up from idle: on
    this package's 2-vCPU machines (a haltpoll guest that halts at once) a halted vCPU takes
    tens of microseconds to wake, and the two-process loop wakes five threads a period; with
    0 an idle CPU polls instead (BENCHMARKS.md, "Real time through DDS"). It is machine-wide
    (every CPU, as long as the node runs) and costs the power of CPUs that never sleep: the
    robot computer's owner's choice, so not asked by default (config/hardware.yaml says how).

Because the participant's threads must be created after the policy is set, the values are
read here from the command line (``-p NAME:=VALUE`` after ``--ros-args``, ``--params-file``
sections for this node or a wildcard) before ``rclpy.init``; the node still declares them
(read-only, so ``ros2 param get`` shows them and a ``set`` is refused with the reason).

Permission: SCHED_FIFO needs an rtprio limit (``ulimit -r``) at least the priority, or
CAP_SYS_NICE; mlockall needs an unlimited memlock limit or CAP_IPC_LOCK; cpu_dma_latency needs
write access to /dev/cpu_dma_latency (root's by default). Where one is missing
the node logs **one** warning naming what to configure and runs on with what it got.

Lockstep: a lockstep arm_sim never sleeps (it integrates the next step as soon as the answer
is in), so at SCHED_FIFO it would take its CPU whole; with RT throttling off
(``/proc/sys/kernel/sched_rt_runtime_us`` = -1 or equal to the period) nothing would get it
back. ``thread_priority`` > 0 with ``lockstep: true`` is therefore refused at start-up (exit 2,
the rule named), whatever the kernel: a node must not be able to freeze its host.

The composed pipeline (nodes/compose.py) is one process: it takes the highest priority and
the lowest latency its nodes ask (``merged``), and the same lockstep rule.
"""
from __future__ import annotations

import ctypes
import os
import resource
import struct
from dataclasses import dataclass

import yaml

from ..core.params.spec import SCHEDULING_PARAMS, ParameterError
from .params_files import applies, params_files, sections

NAMES = tuple(p.name for p in SCHEDULING_PARAMS)
_MCL_CURRENT, _MCL_FUTURE = 1, 2
_CAP_IPC_LOCK, _CAP_SYS_NICE = 14, 23

#: What the warning names: the limits and capabilities to configure.
HOW_TO = ('configure it: an rtprio limit >= the priority and memlock unlimited for the user '
          '(/etc/security/limits.conf: "<user> - rtprio 99", "<user> - memlock unlimited"; '
          'or CAP_SYS_NICE and CAP_IPC_LOCK); in docker: --cap-add=sys_nice '
          '--ulimit rtprio=99 --ulimit memlock=-1; for cpu_dma_latency, write access to '
          '/dev/cpu_dma_latency (root, or a udev rule giving the user\'s group write access)')
DMA_LATENCY = '/dev/cpu_dma_latency'
_held = []  # the open PM QoS requests: the latency holds while the file is open


@dataclass(frozen=True)
class Request:
    """What the command line asks (thread_priority, lock_memory, cpu_affinity,
    cpu_dma_latency)."""

    thread_priority: int = 0
    lock_memory: bool = False
    cpu_affinity: tuple = ()
    cpu_dma_latency: int = -1

    @property
    def ordinary(self) -> bool:
        return self.thread_priority == 0 and not self.lock_memory and not self.cpu_affinity \
            and self.cpu_dma_latency < 0


@dataclass(frozen=True)
class Applied:
    """What :func:`apply` got.

    Attributes
    ----------
    request : Request
    fifo_threads : int
        threads set to SCHED_FIFO (0 if not asked or not permitted).
    locked : bool
        mlockall succeeded.
    cpus : tuple
        the CPUs every thread may run on afterwards.
    latency_us : int or None
        the wake-up latency [us] this process holds the CPUs to (None: not asked or refused).
    warning : str or None
        the one warning to log (what was refused and what to configure), None if all was
        granted.
    """

    request: Request
    fifo_threads: int
    locked: bool
    cpus: tuple
    warning: str | None
    latency_us: int | None = None

    def line(self) -> str:
        """One info line for the node's log."""
        r = self.request
        policy = (f'SCHED_FIFO {r.thread_priority} on {self.fifo_threads} threads'
                  if self.fifo_threads else 'the ordinary scheduler')
        latency = '' if self.latency_us is None else \
            f', CPU wake-up latency held to {self.latency_us} us (every CPU, while it runs)'
        return (f'scheduling: {policy}, memory {"locked" if self.locked else "not locked"}, '
                f'CPUs {list(self.cpus)}{latency}')

    def log(self, logger) -> None:
        logger.info(self.line())
        if self.warning:
            logger.warn(self.warning)


# ---------------------------------------------------------------------- the command line
def _ros_args(argv):
    """(-p values {name: yaml value}, node name remap, namespace remap) of the ROS arguments."""
    params, node, ns = {}, None, None
    ros, it = False, iter(argv)
    for a in it:
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a in ('-p', '--param'):
            name, sep, value = (next(it, '') or '').partition(':=')
            if sep:
                try:
                    params[name] = yaml.safe_load(value)
                except yaml.YAMLError:
                    params[name] = value
        elif ros and a in ('-r', '--remap'):
            src, sep, dst = (next(it, '') or '').partition(':=')
            if src == '__node' or src.endswith(':__node'):
                node = dst
            elif src == '__ns' or src.endswith(':__ns'):
                ns = dst
    return params, node, ns


def startup_values(name: str, argv, names=NAMES + ('lockstep',)) -> dict:
    """The start-up values of `names` for node `name` from `argv`'s ROS arguments (what rcl
    will hand the node: params files in order, then ``-p``); absent names are left out."""
    params, node, ns = _ros_args(argv)
    name = node or name
    fqn = '/' + '/'.join(x for x in ((ns or '').strip('/'), name) if x)
    out = {}
    for path in params_files(argv):
        try:
            with open(path, encoding='utf-8') as f:
                data = yaml.safe_load(f)
        except (OSError, yaml.YAMLError):
            continue  # rclpy.init refuses it with its own message
        for section, values in sections(data):
            if applies(section, fqn):
                out.update({k: values[k] for k in names if k in values})
    out.update({k: params[k] for k in names if k in params})
    return out


def request(name: str, argv, lockstep_rule: bool = False) -> Request:
    """The scheduling `name` is asked for on the command line; ParameterError for a value
    that breaks a rule (a range, a type, thread_priority with lockstep when `lockstep_rule`)."""
    v = startup_values(name, argv)
    prio = v.get('thread_priority', 0)
    if isinstance(prio, bool) or not isinstance(prio, int) or not 0 <= prio <= 99:
        raise ParameterError(f'thread_priority = {prio!r} must be an integer in [0, 99]')
    lock = v.get('lock_memory', False)
    if not isinstance(lock, bool):
        raise ParameterError(f'lock_memory = {lock!r} must be true or false')
    cpus = v.get('cpu_affinity', []) or []
    if not isinstance(cpus, list) or not all(isinstance(c, int) and not isinstance(c, bool)
                                             and c >= 0 for c in cpus):
        raise ParameterError(f'cpu_affinity = {cpus!r} must be a list of CPU numbers >= 0')
    latency = v.get('cpu_dma_latency', -1)
    if isinstance(latency, bool) or not isinstance(latency, int) or latency < -1:
        raise ParameterError(f'cpu_dma_latency = {latency!r} must be an integer >= 0 [us], or '
                             '-1 (not asked)')
    if lockstep_rule and prio > 0 and v.get('lockstep') is True:
        raise ParameterError(
            f'thread_priority = {prio} with lockstep: true is refused: a lockstep simulation '
            'never sleeps, and at SCHED_FIFO it would take its CPU whole (no RT throttling '
            'here to stop it); use thread_priority 0 for lockstep, or lockstep: false')
    return Request(prio, lock, tuple(cpus), latency)


def merged(*requests: Request) -> Request:
    """One process for several nodes (nodes/compose.py): the highest priority, memory locked if
    any asks, the first non-empty CPU list, the lowest latency asked."""
    cpus = next((r.cpu_affinity for r in requests if r.cpu_affinity), ())
    asked = [r.cpu_dma_latency for r in requests if r.cpu_dma_latency >= 0]
    return Request(max(r.thread_priority for r in requests),
                   any(r.lock_memory for r in requests), cpus, min(asked) if asked else -1)


# ---------------------------------------------------------------------- applying it
def _tids() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir('/proc/self/task'))
    except OSError:
        return [0]


def _capability(bit: int) -> bool:
    try:
        with open('/proc/self/status', encoding='ascii') as f:
            for line in f:
                if line.startswith('CapEff:'):
                    return bool(int(line.split()[1], 16) >> bit & 1)
    except (OSError, ValueError):
        pass
    return False


def _mlockall() -> int:
    """0, or the errno of mlockall(MCL_CURRENT | MCL_FUTURE)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
        return 0
    return ctypes.get_errno()


def _hold_latency(us: int, path: str = DMA_LATENCY) -> str | None:
    """Ask the PM QoS CPU latency `us` and keep the request open; None, or what failed."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return f'cpu_dma_latency {us}: {path}: {exc.strerror}'
    try:
        os.write(fd, struct.pack('<i', us))  # the kernel reads a 32-bit value (or hex text)
    except OSError as exc:
        os.close(fd)
        return f'cpu_dma_latency {us}: writing {path}: {exc.strerror}'
    _held.append(fd)  # closed by the kernel when the process ends: the request ends with it
    return None


def apply(req: Request) -> Applied:
    """Set what `req` asks on every thread of this process; what was refused goes into one
    warning. ParameterError for a CPU this machine does not have."""
    problems = []
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    if req.cpu_affinity:
        have = os.cpu_count() or 0
        bad = [c for c in req.cpu_affinity if c >= have]
        if bad:
            raise ParameterError(f'cpu_affinity = {list(req.cpu_affinity)}: no CPU {bad} on '
                                 f'this machine (CPUs 0-{have - 1})')
        for tid in _tids():
            try:
                os.sched_setaffinity(tid, req.cpu_affinity)
            except ProcessLookupError:
                pass  # the thread ended meanwhile
            except OSError as exc:
                problems.append(f'cpu_affinity {list(req.cpu_affinity)}: {exc.strerror}')
                break
        cpus = tuple(sorted(os.sched_getaffinity(0)))
    locked = False
    if req.lock_memory:
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        if soft != resource.RLIM_INFINITY and not _capability(_CAP_IPC_LOCK):
            problems.append(f'lock_memory: the memlock limit is {soft} bytes, not unlimited '
                            '(locking future allocations against it would fail them)')
        else:
            err = _mlockall()
            locked = err == 0
            if err:
                problems.append(f'lock_memory: mlockall failed: {os.strerror(err)}')
    fifo, refused = 0, False
    if req.thread_priority > 0:
        param = os.sched_param(req.thread_priority)
        for tid in _tids():
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
                fifo += 1
            except ProcessLookupError:
                pass
            except PermissionError:
                soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
                problems.append(f'thread_priority {req.thread_priority}: SCHED_FIFO not '
                                f'permitted (rtprio limit {soft}, CAP_SYS_NICE '
                                f'{"present" if _capability(_CAP_SYS_NICE) else "absent"}); '
                                'running on the ordinary scheduler')
                refused = True
                break
        if refused and fifo:  # refused part-way: leave no thread half-promoted
            for tid in _tids():
                try:
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            fifo = 0
    latency = None
    if req.cpu_dma_latency >= 0:
        failed = _hold_latency(req.cpu_dma_latency)
        if failed:
            problems.append(failed)
        else:
            latency = req.cpu_dma_latency
    warning = None
    if problems:
        warning = ('real-time scheduling not granted: ' + '; '.join(problems) + '. To '
                   + HOW_TO + '. The node runs on.')
    return Applied(req, fifo, locked, cpus, warning, latency)


def thread_policies(pid: int | str = 'self') -> dict:
    """{tid: (policy, priority)} of every thread of `pid` from /proc (for tests and checks)."""
    out = {}
    for t in os.listdir(f'/proc/{pid}/task'):
        try:
            out[int(t)] = (os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
        except (ProcessLookupError, PermissionError):
            pass
    return out

