"""TVSL_DDS_PROFILE (tvsl_control/nodes/dds.py): the choice, and the profile a node process
really loads, seen from outside -- the log line it prints and the UDP sockets its Fast DDS
participant binds (read from /proc). Every process here runs with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: binding a socket to 0.0.0.0 sends nothing anywhere."""
from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tools.soak import sockets
from tvsl_control.nodes import dds

REPO = Path(__file__).resolve().parents[1]
PAPER000 = REPO / 'config' / 'paper000_tvsl.yaml'


def test_choice_and_what_it_sets(tmp_path):
    env = {}
    assert dds.choice(env) == 'system' == dds.DEFAULT  # the users' default
    assert dds.apply_dds_profile(env) is None and dds.FASTDDS_ENV not in env  # Fast DDS defaults
    own = {dds.FASTDDS_ENV: '/mine.xml'}
    assert dds.apply_dds_profile(own) == '/mine.xml' and own[dds.FASTDDS_ENV] == '/mine.xml'
    for word in ('system', 'none', ' System '):  # 'none': the old name
        env = {dds.PROFILE_ENV: word, dds.FASTDDS_ENV: '/mine.xml'}
        assert dds.apply_dds_profile(env) == '/mine.xml'
    env = {dds.PROFILE_ENV: 'loopback', dds.FASTDDS_ENV: '/mine.xml'}  # explicit: it wins
    assert dds.apply_dds_profile(env) == str(dds.PROFILE) == env[dds.FASTDDS_ENV]
    assert dds.PROFILE.is_file() and '127.0.0.1' in dds.PROFILE.read_text()
    path = tmp_path / 'p.xml'
    path.write_text('<profiles/>')
    env = {dds.PROFILE_ENV: str(path)}
    assert dds.apply_dds_profile(env) == str(path) == env[dds.FASTDDS_ENV]
    with pytest.raises(dds.DdsProfileError, match='loopback, system or the path'):
        dds.apply_dds_profile({dds.PROFILE_ENV: str(tmp_path / 'missing.xml')})
    assert 'loopback only' in dds.describe({dds.PROFILE_ENV: 'loopback',
                                            dds.FASTDDS_ENV: str(dds.PROFILE)})


def wait_for_line(proc, needle: str, timeout: float = 60.0) -> str:
    """Output of `proc` up to the first line holding `needle`."""
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line)
            if needle in line:
                return ''.join(seen)
    raise AssertionError(f'no {needle!r} from the node:\n' + ''.join(seen))


def rtps_sockets(pid: int, domain: int) -> set[tuple[str, int]]:
    """The sockets on the domain's RTPS ports (7400 + 250 * domain and the 250 after it:
    discovery and user traffic of its participants)."""
    base = 7400 + 250 * domain
    return {(s['ip'], s['port']) for s in sockets(pid)
            if s['proto'] == 'udp' and base <= s['port'] < base + 250}


def node_bindings(ros, domain_id, env_changes: dict) -> tuple[str, set]:
    """Start arm_sim with `env_changes` (None: remove), return its DDS log line and the
    addresses of its RTPS sockets."""
    env = dict(ros.env)
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    proc = ros.start('tvsl_control.nodes.arm_sim', '--ros-args', '--params-file',
                     str(PAPER000), env=env)
    try:
        log = wait_for_line(proc, 'DDS: ')
        line = next(x for x in log.splitlines() if 'DDS: ' in x)
        socks = rtps_sockets(proc.pid, domain_id)
    finally:
        ros.stop(proc)
    assert socks, 'the participant bound no socket on its domain ports'
    return line, {a for a, _ in socks}


def test_loopback_profile_binds_127_0_0_1_only(ros, domain_id):
    line, addresses = node_bindings(ros, domain_id, {'TVSL_DDS_PROFILE': 'loopback',
                                                     'FASTRTPS_DEFAULT_PROFILES_FILE': None})
    assert 'TVSL_DDS_PROFILE=loopback' in line and str(dds.PROFILE) in line
    assert addresses == {'127.0.0.1'}  # a peer on another host can never reach it


def test_system_default_binds_every_interface(ros, domain_id):
    """The users' default: Fast DDS's own transports, which listen on every interface (a
    controller_manager on another host is reachable once discovery allows it)."""
    line, addresses = node_bindings(ros, domain_id, {'TVSL_DDS_PROFILE': None,
                                                     'FASTRTPS_DEFAULT_PROFILES_FILE': None})
    assert 'TVSL_DDS_PROFILE=system' in line and 'Fast DDS defaults' in line
    assert '0.0.0.0' in addresses and '127.0.0.1' not in addresses


def test_system_keeps_the_users_own_profile(ros, domain_id, tmp_path):
    """`system` hands Fast DDS the user's FASTRTPS_DEFAULT_PROFILES_FILE untouched: a profile
    of the test's own (UDP on 127.0.0.1 only, no shared memory): the node names it, and its
    sockets are not those of Fast DDS's defaults."""
    own = tmp_path / 'users_profile.xml'
    own.write_text("""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors><transport_descriptor>
    <transport_id>users_udp</transport_id><type>UDPv4</type>
    <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
  </transport_descriptor></transport_descriptors>
  <participant profile_name="users" is_default_profile="true"><rtps>
    <userTransports><transport_id>users_udp</transport_id></userTransports>
    <useBuiltinTransports>false</useBuiltinTransports>
  </rtps></participant>
</profiles>
""")
    line, addresses = node_bindings(ros, domain_id, {'TVSL_DDS_PROFILE': 'system',
                                                     'FASTRTPS_DEFAULT_PROFILES_FILE': str(own)})
    assert f'profile {own}' in line and 'TVSL_DDS_PROFILE=system' in line
    assert addresses == {'127.0.0.1'}


def test_bad_choice_is_one_line_and_exit_2(ros, tmp_path):
    env = dict(ros.env, TVSL_DDS_PROFILE=str(tmp_path / 'nope.xml'))
    for module in ('tvsl_control.nodes.arm_sim', 'tvsl_control.nodes.mcap_recorder'):
        proc = ros.start(module, env=env)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 2, out
        assert out.strip().count('\n') == 0 and 'TVSL_DDS_PROFILE=' in out, out


# ------------------------------------------------- two "hosts": network namespaces of the test's own
class TwoHosts:
    """Two network namespaces joined by a veth pair (10.213.<k>.1 and .2/24), each with only
    `lo` and its end of the pair up and a multicast route onto the pair: what two machines on
    one subnet see. Nothing in them can reach this machine's own interfaces."""

    def __init__(self, tag: str, subnet: int):
        self.ns = (f'tvsl{tag}a', f'tvsl{tag}b')
        self.subnet = subnet

    def ip(self, *args: str) -> None:
        out = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, f'ip {" ".join(args)}: {out.stderr.strip()}'

    def __enter__(self):
        a, b = self.ns
        self.ip('netns', 'add', a)
        try:
            self.ip('netns', 'add', b)
            self.ip('link', 'add', 'veth0', 'netns', a, 'type', 'veth', 'peer', 'name', 'veth0',
                    'netns', b)
            for k, ns in enumerate(self.ns, start=1):
                self.ip('-n', ns, 'addr', 'add', f'10.213.{self.subnet}.{k}/24', 'dev', 'veth0')
                self.ip('-n', ns, 'link', 'set', 'lo', 'up')
                self.ip('-n', ns, 'link', 'set', 'veth0', 'up')
                self.ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', 'veth0')
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        for ns in self.ns:  # deleting a namespace removes its end of the pair, and the pair
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, timeout=30)


def in_namespace(ros, ns: str, module: str, *args: str, env: dict):
    """`python -m tvsl_control.nodes.MODULE ARGS` inside namespace `ns`, reaped by `ros`."""
    proc = subprocess.Popen(['ip', 'netns', 'exec', ns, sys.executable, '-m',
                             'tvsl_control.nodes.' + module, *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ros.procs.append(proc)
    return proc


def two_host_run(ros, profile: str, timeout: float,
                 quiet: float | None = None) -> tuple[str, str, bool]:
    """arm_sim (lockstep, 0.2 s of paper 000) on host A, smc_controller on host B, both with
    TVSL_DDS_PROFILE=`profile` and Jazzy's default discovery range (SUBNET) inside the
    namespaces; (arm_sim's output, the controller's, whether arm_sim finished). `quiet`: stop
    arm_sim that many seconds after it said it waits for a subscriber (`timeout` then bounds
    its start-up too), instead of at `timeout` from its start."""
    env = dict(ros.env, TVSL_DDS_PROFILE=profile, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    tag = f'{os.getpid() % 10000}{profile[0]}'
    with TwoHosts(tag, os.getpid() % 200 + (1 if profile == 'system' else 0)) as hosts:
        ctl = in_namespace(ros, hosts.ns[1], 'smc_controller', '--ros-args', '--params-file',
                           str(PAPER000), env=env)
        sim = in_namespace(ros, hosts.ns[0], 'arm_sim', '--ros-args', '--params-file',
                           str(PAPER000), '-p', 'duration:=0.2', env=env)
        if quiet is None:
            try:
                out, _ = sim.communicate(timeout=timeout)
                finished = sim.returncode == 0 and 'finished: 100 steps' in out
            except subprocess.TimeoutExpired:
                finished = False
                out = ros.stop(sim)
        else:
            out = _until_quiet(sim, timeout, quiet)
            finished = sim.returncode == 0 and 'finished: 100 steps' in out
        ctl_out = ros.stop(ctl)
    return out, ctl_out, finished


def _until_quiet(sim, timeout: float, quiet: float) -> str:
    """arm_sim's output, read as it comes; SIGINT `quiet` s after its 'waiting for 1
    subscribers' line (or at `timeout` from now, or when it exits)."""
    lines = []

    def read():
        for line in iter(sim.stdout.readline, ''):
            lines.append(line)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline, seen = time.monotonic() + timeout, None
    while time.monotonic() < deadline and sim.poll() is None:
        if seen is None and any('waiting for 1 subscribers' in ln for ln in list(lines)):
            seen = time.monotonic()
        if seen is not None and time.monotonic() - seen >= quiet:
            break
        time.sleep(0.1)
    if sim.poll() is None:
        sim.send_signal(signal.SIGINT)
    try:
        sim.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        sim.kill()
        sim.wait()
    reader.join(timeout=5.0)
    return ''.join(lines)


def test_system_profile_reaches_a_controller_on_another_host(ros):
    """The users' default across two hosts: arm_sim finds smc_controller over the subnet and
    runs its 100 lockstep steps on the controller's commands."""
    out, ctl_out, finished = two_host_run(ros, 'system', timeout=120.0)
    assert finished, out + ctl_out
    assert 'TVSL_DDS_PROFILE=system' in out and 'TVSL_DDS_PROFILE=system' in ctl_out


def test_loopback_profile_never_finds_the_other_host(ros):
    """The same two hosts with the loopback profile: arm_sim, up and waiting for a subscriber
    of joint_states, never gets one (the controller on the other host, up and active, answers
    nothing) for more than 6 s -- the multi-host failure the README warns about. 6 s is more
    than the whole system run above takes here (5 s, start-up included), and discovery with
    the loopback profile on one host takes well under a second (participant announcements
    every 0.25 s: test_nodes). Held from arm_sim's own log stamps, so a slow start-up cannot
    pass for a failed discovery (measured: 10.2 s waited in a 15 s run; now 7 s are waited
    from that line, however long the start-up takes, up to 60 s)."""
    out, ctl_out, finished = two_host_run(ros, 'loopback', timeout=60.0, quiet=7.0)
    print(out, ctl_out, sep='\n')
    assert not finished, out
    assert 'TVSL_DDS_PROFILE=loopback' in out and 'TVSL_DDS_PROFILE=loopback' in ctl_out

    def stamp(text, words):
        (line,) = [ln for ln in text.splitlines() if words in ln]
        return float(re.match(r'\[INFO\] \[(\d+\.\d+)\]', line)[1])
    waited = (stamp(out, 'stopped: 0 steps, sim time 0.000 s')
              - stamp(out, 'waiting for 1 subscribers of joint_states (have 0)'))
    assert waited > 6.0, out
    assert 'active: the motion starts at the next joint_states' in ctl_out
    assert 'answered 0 states' in ctl_out and 'finished' not in out
