"""The suite's clean-up of dead Fast DDS shared-memory ports (conftest.clear_stale_shm_ports), on
files made here in a directory of the test's own (not /dev/shm), and on a live node's port."""
from __future__ import annotations

import fcntl
import os

from conftest import SHM_DIR, Launcher, clear_stale_shm_ports, ros_env
from test_nodes import SIM, wait_until

D = 9  # RTPS ports 9650..9899


def _port(d: int, n: int, where) -> list:
    """The files of port 7400 + 250 d + n: the port, its mutex, and (n odd) a lock file."""
    name = f'fastrtps_port{7400 + 250 * d + n}'
    files = [where / name, where / f'sem.{name}_mutex']
    if n % 2:
        files.append(where / f'{name}_el')
    for f in files:
        f.write_bytes(b'\0' * 32)
    return files


def test_dead_ports_of_the_domain_go_and_live_or_other_ones_stay(tmp_path):
    no_lock = _port(D, 10, tmp_path)       # its lock file gone (what `fastdds shm clean` misses)
    unlocked = _port(D, 11, tmp_path)      # a lock file nobody holds: its owner died
    held = _port(D, 13, tmp_path)          # a live participant's port: its lock is held
    other = _port(D + 1, 11, tmp_path)     # another domain's
    with open(held[2], 'ab') as fd:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        removed = clear_stale_shm_ports(D, tmp_path)
    assert sorted(removed) == sorted(f.name for f in no_lock + unlocked)
    assert not any(f.exists() for f in no_lock + unlocked)
    assert all(f.exists() for f in held + other)


def test_a_running_nodes_port_is_kept(ros, domain_id):
    """A real arm_sim's port in /dev/shm: held, so kept; gone with the node."""
    sim = ros.start(SIM, '--ros-args', '-p', 'lockstep:=false', '-p', 'duration:=0.0')
    lo, hi = 7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1)

    def ports():
        return {n for n in os.listdir(SHM_DIR) if n.startswith('fastrtps_port')
                and n[13:].isdigit() and lo <= int(n[13:]) < hi}

    wait_until(lambda: ports(), 30.0, "arm_sim's shared-memory port")
    mine = ports()
    assert clear_stale_shm_ports(domain_id) == [] and ports() == mine
    ros.stop(sim)
    assert not ports() & mine, 'a node that exits closes its port'


def test_a_process_deaf_to_sigint_leaves_its_stack(tmp_path):
    """Launcher.stop on a process that ignores SIGINT (what a node stuck inside a C call is):
    killed after the timeout, and its output ends with where its threads were (py-spy)."""
    ready = tmp_path / 'ready'
    (tmp_path / 'deaf_node.py').write_text(
        'import pathlib, signal, sys, time\n'
        'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
        'def stuck_in_a_call():\n'
        f'    pathlib.Path({str(ready)!r}).touch()\n'
        '    time.sleep(120)\n'
        'stuck_in_a_call()\n')
    launcher = Launcher(dict(ros_env(D), PYTHONPATH=str(tmp_path)))
    proc = launcher.start('deaf_node')
    wait_until(ready.exists, 30.0, 'the process to start')
    out = launcher.stop(proc, timeout=1.0)
    assert proc.returncode == -9
    assert 'did not stop on SIGINT' in out and 'stuck_in_a_call (deaf_node.py:5)' in out, out
    launcher.stop_all()
