"""Shared fixtures: ROS processes on loopback only, a DDS domain of their own per test."""
from __future__ import annotations

import fcntl
import itertools
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_domains = itertools.count()

# The tests run loopback-only: TVSL_DDS_PROFILE=loopback (tvsl_control/nodes/fastdds.xml:
# shared memory and UDP on 127.0.0.1, quick participant announcements) for this process's
# participants and, through the environment, for every node a test starts (the users' default
# is `system`, nodes/dds.py); TVSL_DDS_PROFILE=system in the environment runs everything on
# Fast DDS's defaults instead (still LOCALHOST discovery).
sys.path.insert(0, str(REPO))
from tvsl_control.nodes.dds import apply_dds_profile  # noqa: E402

os.environ.setdefault('TVSL_DDS_PROFILE', 'loopback')
apply_dds_profile()


def ros_env(domain_id: int) -> dict:
    """Environment for a ROS process: loopback discovery, its own domain, the repo importable."""
    _no_dds_here('ros_env()')
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    env['MPLBACKEND'] = 'Agg'
    return env


# --- Two groups (`make test`): the in-process group on both cores (pytest-xdist), then the DDS
# group alone, its real-time tests unloaded by a neighbour. A test is in the DDS group when it
# uses one of DDS_FIXTURES (directly or through another fixture: `ros`, `probe`...) or is named
# in DDS_TESTS. The in-process group runs guarded: the suite's ways to a DDS domain
# (new_domain_id, ros_env, rclpy's Context.init) raise there, and ROS_DOMAIN_ID is no number,
# so a process it starts fails its rcl_init too. A test misfiled into it fails loudly.
DDS_FIXTURES = {'domain_id', 'ros_module'}
# tests that reach a domain without those fixtures (the guard below finds them: each fails in
# the in-process group)
DDS_TESTS = {
    'test/test_lean.py::test_each_executor_kind_is_the_executor_it_names',  # rclpy.init here
    'test/test_params_files.py::test_a_section_applies_as_rcl_matches_it',  # rclpy.init here
    'test/test_shm_ports.py::test_a_process_deaf_to_sigint_leaves_its_stack',  # a fixed domain
}
# In the in-process group each module's tests run on one worker (its module fixtures are made
# once), and these modules on one worker together: they read the same cached runs of
# tools.readme_tables (the README's delay tables, the sampling study, paper 000 and 001).
SHARED_RUNS = {'test_readme.py', 'test_delay.py', 'test_envelope_targets.py', 'test_studies.py',
               'test_dsmc.py', 'test_tvsl.py'}
GROUPS = ('all', 'inproc', 'dds')
_NO_DDS = {'on': False}
NO_DDS_DOMAIN = 'none-in-the-inproc-group'


class DdsInProcGroup(RuntimeError):
    """A test of the in-process group reached for DDS."""


def _no_dds_here(what: str) -> None:
    if _NO_DDS['on']:
        raise DdsInProcGroup(
            f'{what} in the in-process group (pytest --group inproc, run in parallel): this '
            'test reaches DDS, so it belongs to the DDS group -- give it the domain_id fixture '
            '(or `ros`) or name it in test/conftest.py DDS_TESTS')


def pytest_addoption(parser):
    parser.addoption('--group', choices=GROUPS, default='all',
                     help='inproc: only the tests that reach no DDS domain, guarded (run them '
                          'with -n 2); dds: only the others; all (default): every test')


def touches_dds(item) -> bool:
    """True for a test of the DDS group (see DDS_FIXTURES)."""
    if DDS_FIXTURES & set(getattr(item, 'fixturenames', ())):
        return True
    nodeid = item.nodeid
    return any(nodeid == name or nodeid.startswith(name + '::') or nodeid.startswith(name + '[')
               for name in DDS_TESTS)


def pytest_configure(config):
    if config.getoption('group') != 'inproc':
        return
    _NO_DDS['on'] = True
    os.environ['ROS_DOMAIN_ID'] = NO_DDS_DOMAIN  # for every process a test starts, too
    import rclpy.context
    init = rclpy.context.Context.init

    def guarded_init(self, *args, **kwargs):
        _no_dds_here('rclpy Context.init (rclpy.init)')
        return init(self, *args, **kwargs)  # (not reached)

    rclpy.context.Context.init = guarded_init


def pytest_collection_modifyitems(config, items):
    group = config.getoption('group')
    if group == 'all':
        return
    dds = {item.nodeid for item in items if touches_dds(item)}
    keep = [item for item in items if (item.nodeid in dds) == (group == 'dds')]
    dropped = [item for item in items if (item.nodeid in dds) != (group == 'dds')]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
    items[:] = keep
    if group == 'inproc':  # the work units of `--dist loadgroup`
        for item in items:
            module = Path(str(item.fspath)).name
            item.add_marker(pytest.mark.xdist_group('shared_runs' if module in SHARED_RUNS
                                                    else module))


SHM_DIR = Path('/dev/shm')


def _lock_held(path: Path) -> bool:
    """True if a live process holds Fast DDS's lock file `path` (as `fastdds shm clean` tests)."""
    try:
        with open(path, 'rb') as fd:  # (not created when missing)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except FileNotFoundError:
        return False
    except OSError:
        return True


def clear_stale_shm_ports(domain_id: int, shm_dir: Path = SHM_DIR) -> list:
    """Removes the Fast DDS shared-memory ports of `domain_id` that no live process holds.

    A participant that dies without closing (SIGKILL, a crash) leaves its port in /dev/shm
    (fastrtps_port<N>, its lock file and sem.fastrtps_port<N>_mutex). A later participant of
    the same domain and participant id opens that port again, and sometimes its data never
    arrives: domain 9 here failed three runs of three in a row (arm_sim's states never reached
    the test) with two such ports, left without their lock file hours before, and passed once
    they were removed. `fastdds shm clean` finds only ports whose lock file is still there;
    this removes the ports whose lock file is gone too. Only this domain's RTPS port range."""
    lo, hi = 7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1)
    removed = []
    try:
        names = os.listdir(shm_dir)
    except FileNotFoundError:
        return removed
    for name in names:
        m = re.fullmatch(r'fastrtps_port(\d+)', name)
        if not m or not lo <= int(m.group(1)) < hi:
            continue
        if _lock_held(shm_dir / f'{name}_el') or _lock_held(shm_dir / f'{name}_sl'):
            continue
        for stale in (name, f'{name}_el', f'{name}_sl', f'sem.{name}_mutex'):
            try:
                (shm_dir / stale).unlink()
                removed.append(stale)
            except FileNotFoundError:
                pass
    return removed


def new_domain_id() -> int:
    """A domain id unlikely to be used by a parallel run (pid-based) or by another test here,
    cleared of the shared-memory ports that dead participants left in it."""
    _no_dds_here('new_domain_id()')
    domain = 1 + (os.getpid() * 7 + next(_domains)) % 100
    clear_stale_shm_ports(domain)
    return domain


@pytest.fixture
def domain_id() -> int:
    """A domain id unlikely to be used by a parallel run (pid-based) or by another test here."""
    return new_domain_id()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keeps each phase's report on the item, so a fixture's teardown knows the test failed."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'report_{report.when}', report)


def ros_launcher(domain_id: int, monkeypatch, request=None):
    """Puts this test process on `domain_id`; yields a process launcher for it, then reaps.

    When the test failed, the output of every process still running at its end is printed
    (pytest shows it under "Captured stdout teardown"): a timeout in a wait then says what
    the nodes were doing."""
    env = ros_env(domain_id)
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        monkeypatch.setenv(key, env[key])
    launcher = Launcher(env)
    yield launcher
    report = getattr(request.node, 'report_call', None) if request is not None else None
    failed = report is not None and report.failed
    if failed:
        print(f'--- ROS_DOMAIN_ID {domain_id}')
    launcher.stop_all(show=failed)
    clear_stale_shm_ports(domain_id)  # what its SIGKILLed nodes left, for a later run here


@pytest.fixture
def ros(domain_id, monkeypatch, request):
    """Puts this test process on the test's domain, and returns a process launcher for it."""
    yield from ros_launcher(domain_id, monkeypatch, request)


@pytest.fixture(scope='module')
def ros_module():
    """`ros` for a module-scoped fixture (one run that several tests read): a domain of its
    own, this process on it until the module's last test is done."""
    with pytest.MonkeyPatch.context() as mp:
        yield from ros_launcher(new_domain_id(), mp)


def _cpu_ticks(pid: int) -> int:
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def kill_while_idle(victim: subprocess.Popen, feeder: subprocess.Popen,
                    quiet: float = 0.1, timeout: float = 10.0) -> None:
    """SIGKILL `victim` at a moment it is idle: `feeder` (the process whose messages keep it
    busy) is stopped (SIGSTOP) until the victim's CPU time stays still for `quiet` s, then
    continued after the kill.

    Why: Fast DDS (2.14) guards each shared-memory port with a process-shared mutex that does not
    survive its holder. A participant SIGKILLed inside a push into a peer's port, or a pop from
    its own, leaves it locked, and the next publisher to that port blocks in its publish for
    good (CI, once: arm_sim deaf to SIGINT and not one re-send in 30 s after the controller's
    SIGKILL). With LOCALHOST discovery rmw_fastrtps adds a shared-memory transport whatever the
    profile says, so the victim cannot simply be kept off it. An idle victim holds no such lock;
    what the nodes do about a dead peer is the same."""
    os.kill(feeder.pid, signal.SIGSTOP)
    try:
        deadline = time.monotonic() + timeout
        last = _cpu_ticks(victim.pid)
        while True:
            time.sleep(quiet)
            now = _cpu_ticks(victim.pid)
            if now == last or time.monotonic() > deadline:
                break
            last = now
        victim.kill()
        victim.wait(timeout=10)
    finally:
        os.kill(feeder.pid, signal.SIGCONT)


def python_stacks(pid: int, timeout: float = 30.0) -> str:
    """Every Python thread of `pid` with its native frames (py-spy from the venv), as text."""
    spy = Path(sys.executable).with_name('py-spy')
    try:
        done = subprocess.run([str(spy), 'dump', '--native', '--pid', str(pid)],
                              capture_output=True, text=True, timeout=timeout)
        text = done.stdout + done.stderr
    except (OSError, subprocess.TimeoutExpired) as exc:
        text = f'(no stack: {exc})'
    return f'\n--- pid {pid} did not stop on SIGINT; its threads (py-spy dump --native):\n{text}'


class Launcher:
    """Starts `python -m MODULE ARGS` processes (as `ros2 run` would) and reaps them."""

    def __init__(self, env: dict):
        self.env = env
        self.procs: list[subprocess.Popen] = []
        self.groups: set[int] = set()  # pids that lead a process group of their own
        self.outputs: dict[int, str] = {}  # what stop() read, by pid

    def start(self, module: str, *args: str, **popen_kwargs) -> subprocess.Popen:
        # a process group of its own: what it starts (tvsl_demo's and soak's nodes) is reaped
        # with it, so no node outlives its test and joins a later test that reuses the domain
        kwargs = dict(env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                      start_new_session=True)
        kwargs.update(popen_kwargs)
        proc = subprocess.Popen([sys.executable, '-m', module, *args], **kwargs)
        self.procs.append(proc)
        if kwargs['start_new_session']:
            self.groups.add(proc.pid)
        return proc

    def stop(self, proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 10.0) -> str:
        """Sends `sig`, waits, returns the combined output."""
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            out, _ = proc.communicate(timeout=timeout)
            stack = ''
        except subprocess.TimeoutExpired:
            # deaf to SIGINT: its main thread is stuck in a C call (rclpy's handler runs between
            # bytecodes). Where it is stuck is the evidence: a Fast DDS publish blocked on a
            # shared-memory port lock that a SIGKILLed peer died holding, say
            stack = python_stacks(proc.pid)
            proc.kill()
            out, _ = proc.communicate()
        self.outputs[proc.pid] = (out or '') + stack
        return (out or '') + stack

    def stop_all(self, show: bool = False, tail: int = 80):
        """Stops what still runs; `show`: prints the end of every process's output (of those
        stopped or read by the test too), in the order they were started."""
        for proc in self.procs:
            running = proc.poll() is None
            if running or (show and proc.pid not in self.outputs and proc.stdout is not None
                           and not proc.stdout.closed):
                self.stop(proc, timeout=5.0)
            if show:
                lines = self.outputs.get(proc.pid, '(read by the test)').splitlines()[-tail:]
                print(f'--- {" ".join(proc.args[2:3])} (pid {proc.pid}, exit {proc.returncode}'
                      f'{", stopped at teardown" if running else ""}), last {len(lines)} lines:',
                      *lines, sep='\n')
            if proc.pid in self.groups:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)  # whatever of its group is still there
                except (ProcessLookupError, PermissionError):
                    pass
