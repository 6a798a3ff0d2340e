"""The socket audit of soak (README "Nothing listens beyond DDS"): it passes the sockets the
nodes really hold and fails on a listener beyond loopback.

The sockets audited are real ones, read from /proc/PID/fd and /proc/PID/net of a child process
that binds them (bind only: nothing is sent, nothing leaves the machine) or of a real node.
"""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tools import soak

# A child that binds the sockets given as (kind, ip, port) on its command line, says 'ready',
# and holds them until its stdin closes. Port 0: an ephemeral port. 'tcp' also listens.
_CHILD = r'''
import socket, sys
held = []
for spec in sys.argv[1:]:
    kind, ip, port = spec.split(',')
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == 'tcp' else socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((ip, int(port)))
    if kind == 'tcp':
        s.listen()
    held.append(s)
print('ready', flush=True)
sys.stdin.read()
'''


def _audit(domain_id, *specs, interfaces=None):
    """The violations soak finds in a child holding `specs`, and its sockets."""
    child = subprocess.Popen([sys.executable, '-c', _CHILD, *specs], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == 'ready'
        socks = soak.sockets(child.pid)
        return soak.socket_violations(socks, domain_id, interfaces=interfaces), socks
    finally:
        child.stdin.close()
        child.wait(timeout=10)


# an interface address to bind (bind only), as Fast DDS does; 127.0.0.2 stands in for it (and
# is then passed as the interface) on a machine with loopback only
ETH = sorted(soak.interface_addresses() or {'127.0.0.2'})[0]
IFS = {ETH}


def _participant(domain_id, eth=ETH):
    """What a node holds with its loopback profile (measured: README): the unicast RTPS pair
    7410 + 250 d (+1) and a unique-flow port on 127.0.0.1, send sockets on ephemeral ports on
    127.0.0.1, 0.0.0.0 and the interface address. Offsets 20 / 21 keep clear of a real
    participant of this domain (participant ids 0..4 take +10..+19)."""
    base = 7400 + 250 * domain_id
    return (f'udp,127.0.0.1,{base + 20}', f'udp,127.0.0.1,{base + 21}', 'udp,127.0.0.1,7390',
            'udp,127.0.0.1,0', 'udp,0.0.0.0,0', f'udp,{eth},0')


DOMAIN = 97      # the ports used here, 7390 and 31650 + 20 / 21, not one of the suite's domains


def test_a_participants_sockets_pass_and_a_listener_beyond_loopback_fails():
    bad, socks = _audit(DOMAIN, *_participant(DOMAIN), interfaces=IFS)
    assert len(socks) == 6 and bad == [], (socks, bad)


@pytest.mark.parametrize('extra, why', [
    ('udp,0.0.0.0,{rtps}', 'not on loopback'),              # what Fast DDS defaults bind
    ('udp,0.0.0.0,0', 'a second socket on 0.0.0.0'),        # a 0.0.0.0 listener, ephemeral
    ('udp,{eth},{rtps}', 'not on loopback'),                # an RTPS port on eth0
    ('udp,239.255.0.1,{mcast}', 'a multicast listener'),    # SPDP multicast port of the domain
    ('tcp,127.0.0.1,0', 'not UDP'),                         # a TCP listener, even on loopback
    ('udp,127.0.0.1,5353', 'port outside the DDS ranges'),
])
def test_the_audit_fails_on_a_listener_beyond_dds(extra, why):
    base = 7400 + 250 * DOMAIN
    spec = extra.format(rtps=base + 30, mcast=base, eth=ETH)
    bad, socks = _audit(DOMAIN, *_participant(DOMAIN), spec, interfaces=IFS)
    assert len(bad) == 1 and why in bad[0], (bad, socks)


def test_a_0000_socket_outside_a_participant_is_a_violation():
    """The send-socket exception needs a participant (a 127.0.0.1 socket in the RTPS range):
    a lone process bound to 0.0.0.0 on an ephemeral port is a listener, nothing else."""
    bad, socks = _audit(DOMAIN, 'udp,0.0.0.0,0')
    assert len(socks) == 1 and len(bad) == 1 and 'not on loopback' in bad[0], (bad, socks)


def _node_sockets(ros, tmp_path, **env):
    """The sockets of a real mcap_recorder once they have stopped changing for 1 s."""
    ros.env.update(env)
    if env.get('TVSL_DDS_PROFILE') == 'none':     # conftest set the profile for this process
        ros.env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    proc = ros.start('tvsl_control.nodes.mcap_recorder', '--ros-args', '-p',
                     f'output:={tmp_path / "bag"}')
    try:
        seen, since, deadline = None, time.monotonic(), time.monotonic() + 60.0
        while time.monotonic() < deadline:
            now = sorted((s['proto'], s['ip'], s['port']) for s in soak.sockets(proc.pid))
            if now != seen:
                seen, since = now, time.monotonic()
            elif now and time.monotonic() - since > 1.0:
                return soak.sockets(proc.pid)
            time.sleep(0.05)
        raise AssertionError(f'sockets never settled: {seen}')
    finally:
        ros.stop(proc)


def test_a_node_passes_the_audit_and_fails_it_with_fast_dds_defaults(ros, tmp_path, domain_id):
    """With its profile a node holds exactly the six sockets the README lists; with
    TVSL_DDS_PROFILE=none (Fast DDS's defaults) its RTPS ports are on 0.0.0.0 and the audit
    says so."""
    socks = _node_sockets(ros, tmp_path)
    assert soak.socket_violations(socks, domain_id) == [], socks
    on = sorted(s['ip'] for s in socks)
    ifs = soak.interface_addresses()
    assert len(socks) == 6 and on.count('127.0.0.1') == 4 and on.count('0.0.0.0') == 1, socks
    assert all(ip in ('127.0.0.1', '0.0.0.0') or ip in ifs for ip in on), (socks, ifs)
    defaults = _node_sockets(ros, tmp_path / 'defaults', TVSL_DDS_PROFILE='none')
    bad = soak.socket_violations(defaults, domain_id)
    rtps = range(7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1))
    assert any(f'0.0.0.0:{s["port"]}' in b for b in bad for s in defaults if s['port'] in rtps)
