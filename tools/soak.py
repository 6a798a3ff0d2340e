"""soak: the node pipeline over a long simulated run, with memory and sockets watched.

    python -m tools.soak [--duration 600] [--scenario paper000] [--output out/soak]
                                    [--overwrite] [--retarget S] [--sample S] [--json FILE]
                                    [--max-growth MB]

Starts mcap_recorder, smc_controller and arm_sim (lockstep, ``duration`` simulated seconds) as
separate processes on loopback, as tvsl_demo does. With --retarget S the scenario is looped:
every S seconds of wall time ``target_positions`` is set (the way ``ros2 param set`` does it)
alternately to arm_sim's initial position and back to the scenario's target, so each period
is a new motion. Every --sample seconds it reads ``VmRSS`` (resident now) and ``VmHWM`` (peak
resident so far) of each node from /proc/PID/status, and the node's sockets (the socket inodes
in /proc/PID/fd looked up in /proc/net/{tcp,tcp6,udp,udp6,raw,raw6}).

At the end it prints, per node, RSS and peak RSS at the start (the first sample --warmup seconds
after arm_sim started, by default 10 % of the run and at least 5 s: imports, DDS discovery, the
first chunks and the allocator's arenas are done) and at the end (the last sample at least one
period before arm_sim exited, not one taken while it shuts down), and checks:

* the bag is complete: every state 0..N once on joint_states, as many commands, references,
  sliding variables and clock messages, and a finished MCAP (summary present);
* every socket of the nodes is Fast DDS's: UDP only, on 127.0.0.1 on a port of the domain's
  RTPS range (7400 + 250 d .. + 249), Fast DDS's unique-flow range (7000-7399) or an ephemeral
  port of its senders, but for its send sockets on 0.0.0.0 and the interface addresses
  (`socket_violations` names them); no TCP socket at all, no raw socket, no multicast address;
* with --max-growth MB, RSS growth from start to end of every node is below MB.

Exit status 0 if all hold, 1 otherwise; --json FILE writes every number and sample.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import threading
import time
from pathlib import Path

from tvsl_control.core.sim.scenario import ScenarioError, load_scenario

NODES = ('recorder', 'controller', 'sim')
_PROC_NET = ('tcp', 'tcp6', 'udp', 'udp6', 'raw', 'raw6')


# ---------------------------------------------------------------------- /proc readers
def memory_kb(pid: int) -> dict | None:
    """{'rss': VmRSS, 'hwm': VmHWM} in kB, or None once the process is gone."""
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return None
    out = {}
    for line in text.splitlines():
        key, _, value = line.partition(':')
        if key in ('VmRSS', 'VmHWM'):
            out[key[2:].lower()] = int(value.split()[0])
    return out if len(out) == 2 else None


def _hex_address(text: str) -> tuple[str, int]:
    addr, port = text.split(':')
    raw = bytes.fromhex(addr)
    if len(raw) == 4:
        ip = '.'.join(str(b) for b in raw[::-1])
    else:  # /proc/net/*6: four little-endian 32-bit words
        words = [raw[i:i + 4][::-1] for i in range(0, 16, 4)]
        import ipaddress
        ip = str(ipaddress.IPv6Address(b''.join(words)))
    return ip, int(port, 16)


def sockets(pid: int) -> list[dict]:
    """The network sockets a process holds: proto, local ip, port, state (hex, 0A = LISTEN).

    Unix-domain and netlink sockets (not reachable from the network) are not listed.
    """
    try:
        fds = os.listdir(f'/proc/{pid}/fd')
    except OSError:
        return []
    inodes = set()
    for fd in fds:
        try:
            link = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if link.startswith('socket:['):
            inodes.add(link[8:-1])
    out = []
    for proto in _PROC_NET:
        try:
            lines = Path(f'/proc/{pid}/net/{proto}').read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) > 9 and f[9] in inodes:
                ip, port = _hex_address(f[1])
                out.append({'proto': proto, 'ip': ip, 'port': port, 'state': f[3],
                            'inode': f[9]})
    return out


def ephemeral_ports() -> tuple[int, int]:
    try:
        lo, hi = Path('/proc/sys/net/ipv4/ip_local_port_range').read_text().split()
        return int(lo), int(hi)
    except (OSError, ValueError):
        return 32768, 60999


def interface_addresses() -> set[str]:
    """IPv4 addresses of this machine's network interfaces other than loopback (eth0's here)."""
    import fcntl
    import socket
    import struct
    out = set()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for _, name in socket.if_nameindex():
            try:   # SIOCGIFADDR: the interface's IPv4 address (no traffic)
                raw = fcntl.ioctl(probe.fileno(), 0x8915, struct.pack('256s', name[:15].encode()))
            except OSError:
                continue       # no IPv4 address
            ip = socket.inet_ntoa(raw[20:24])
            if not ip.startswith('127.'):
                out.add(ip)
    return out


def socket_violations(socks, domain_id: int, interfaces: set[str] | None = None) -> list[str]:
    """Sockets of one process that break the loopback rule, one line each; [] if none.

    Allowed: UDP on 127.0.0.1 (or ::1) on a port of the domain's RTPS range (7400 + 250 d ..
    + 249), Fast DDS's unique-flow range (7000-7399) or an ephemeral port; and, named exception,
    the send sockets of the UDPv4 transport that rmw_fastrtps adds under
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (no interface whitelist, so Fast DDS 2.14 opens
    its output channel on 0.0.0.0 and, for multicast sends, on every other interface's
    address): in a process that is a participant on loopback (it holds a 127.0.0.1 socket in
    the RTPS range), at most one UDP socket on an ephemeral port bound to 0.0.0.0 and at most
    one per address of `interfaces` (default: this machine's, see `interface_addresses`).
    Everything else is a violation: TCP or raw sockets in any state, an RTPS or flow port (or
    any port but an ephemeral one) on 0.0.0.0 or an interface address, a multicast address
    (224.0.0.0/4, ff00::/8: a multicast listener), ``::``.
    """
    import ipaddress
    rtps = range(7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1))
    flows = range(7000, 7400)
    lo, hi = ephemeral_ports()
    interfaces = interface_addresses() if interfaces is None else set(interfaces)
    participant = any(s['proto'] == 'udp' and s['ip'] == '127.0.0.1' and s['port'] in rtps
                      for s in socks)
    senders: dict[str, int] = {}
    bad = []
    for s in socks:
        what = f'{s["proto"]} {s["ip"]}:{s["port"]}'
        ip = ipaddress.ip_address(s['ip'])
        ephemeral = lo <= s['port'] <= hi
        if not s['proto'].startswith('udp'):
            bad.append(f'{what} (state {s["state"]}): not UDP')
        elif ip.is_multicast:
            bad.append(f'{what}: a multicast listener')
        elif ip.is_loopback:
            if not (s['port'] in rtps or s['port'] in flows or ephemeral):
                bad.append(f'{what}: port outside the DDS ranges of domain {domain_id}')
        elif (s['ip'] == '0.0.0.0' or s['ip'] in interfaces) and ephemeral and participant:
            senders[s['ip']] = senders.get(s['ip'], 0) + 1
            if senders[s['ip']] > 1:
                bad.append(f'{what}: a second socket on {s["ip"]} (Fast DDS sends from one)')
        else:
            bad.append(f'{what}: not on loopback (only a DDS participant\'s send sockets on '
                       'ephemeral ports may be)')
    return bad


class Sampler(threading.Thread):
    """Samples memory and sockets of named pids every `period` seconds until stopped."""

    def __init__(self, pids: dict, period: float = 1.0):
        super().__init__(name='soak-sampler', daemon=True)
        self.pids = dict(pids)
        self.period = period
        self.t0 = time.monotonic()
        self.samples = {name: [] for name in pids}  # name -> [(t, rss_kb, hwm_kb)]
        self.sockets = {name: {} for name in pids}  # name -> {(proto, ip, port, state): sock}
        self._halt = threading.Event()
        self._lock = threading.Lock()

    def add(self, name: str, pid: int) -> None:
        with self._lock:
            self.pids[name] = pid
            self.samples.setdefault(name, [])
            self.sockets.setdefault(name, {})

    def sample(self) -> None:
        t = time.monotonic() - self.t0
        with self._lock:
            pids = dict(self.pids)
        for name, pid in pids.items():
            mem = memory_kb(pid)
            if mem is None:
                continue
            self.samples[name].append((t, mem['rss'], mem['hwm']))
            for s in sockets(pid):
                self.sockets[name].setdefault((s['proto'], s['ip'], s['port'], s['state']), s)

    def run(self) -> None:
        while not self._halt.is_set():
            self.sample()
            self._halt.wait(self.period)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)


def memory_report(samples, t_start: float, t_end: float, t_first: float = 0.0) -> dict:
    """RSS and peak RSS [MB] at the first sample >= t_start and the last <= t_end (and at the
    first sample >= t_first: when arm_sim started)."""
    inside = [s for s in samples if s[0] <= t_end] or samples
    start = next((s for s in inside if s[0] >= t_start), inside[-1])
    end = inside[-1]
    mb = 1 / 1024
    first = next((s for s in samples if s[0] >= t_first), samples[0])
    return {'t_start': round(start[0], 3), 't_end': round(end[0], 3),
            'rss_first_mb': first[1] * mb, 'hwm_first_mb': first[2] * mb,
            'rss_start_mb': start[1] * mb, 'rss_end_mb': end[1] * mb,
            'hwm_start_mb': start[2] * mb, 'hwm_end_mb': end[2] * mb,
            'growth_mb': (end[1] - start[1]) * mb, 'samples': len(samples)}


# ---------------------------------------------------------------------- the bag
def check_bag(path: Path, steps: int, resends: int = 0) -> dict:
    """Counts per topic, completeness of the MCAP, and the joint_states stamps 0..N.

    A lockstep re-send (arm_sim publishes a state again when no command came within 0.2 s) is
    recorded too: joint_states and clock then hold `resends` messages more, with stamps seen
    before; every other topic holds one message per state.
    """
    import numpy as np

    from tvsl_control.bag.reader import read_bag
    out = {'path': str(path), 'problems': []}
    try:
        with read_bag(path) as bag:
            counts = {t: info.count for t, info in bag.topics.items()}
            out['counts'] = counts
            out['complete'] = bool(bag.complete)
            js = bag.joint_states('/joint_states')
            stamps = np.unique(np.asarray(js.stamp_ns))
            want = np.arange(steps + 1, dtype=np.int64) * int(round(bag_period(js) * 1e9))
            out['joint_states_stamps_ok'] = bool(np.array_equal(stamps, want))
    except Exception as exc:  # noqa: BLE001 -- reported, not raised
        out['problems'].append(f'cannot read the bag: {type(exc).__name__}: {exc}')
        return out
    if not out['complete']:
        out['problems'].append('the bag is not finished (no summary)')
    if not out['joint_states_stamps_ok']:
        out['problems'].append(f'joint_states does not hold every state 0..{steps} once')
    for topic in ('/joint_states', '/effort_controller/commands', '/smc_controller/reference',
                  '/smc_controller/sliding', '/clock'):
        want = steps + 1 + (resends if topic in ('/joint_states', '/clock') else 0)
        if topic == '/effort_controller/commands':
            want += 1  # the controller's stop command at its SIGINT (stopped before the recorder)
        if counts.get(topic) != want:
            out['problems'].append(f'{topic}: {counts.get(topic)} messages, expected {want}')
    return out


def bag_period(js) -> float:
    import numpy as np
    d = np.diff(np.unique(np.asarray(js.stamp_ns)))
    return float(np.median(d)) * 1e-9 if d.size else 0.0


# ---------------------------------------------------------------------- retargeting
class Retargeter(threading.Thread):
    """Sets smc_controller's target_positions alternately to `targets`, every `period` s."""

    def __init__(self, targets, period: float, node_name: str = 'smc_controller'):
        super().__init__(name='soak-retarget', daemon=True)
        import rclpy
        from rclpy.parameter_client import AsyncParameterClient
        self.targets = [list(map(float, t)) for t in targets]
        self.period = period
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=['--ros-args', '--disable-rosout-logs'])
        self.node = rclpy.create_node('soak_retarget', context=self.context)
        self.client = AsyncParameterClient(self.node, node_name)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sent = 0
        self.refused = []
        self._halt = threading.Event()

    def run(self) -> None:
        from rclpy.parameter import Parameter
        k = 0
        next_at = time.monotonic() + self.period
        while not self._halt.is_set():
            self.executor.spin_once(timeout_sec=0.05)
            if time.monotonic() < next_at:
                continue
            next_at += self.period
            target = self.targets[k % len(self.targets)]
            k += 1
            future = self.client.set_parameters([Parameter('target_positions', value=target)])
            deadline = time.monotonic() + 5.0
            while not future.done() and time.monotonic() < deadline and not self._halt.is_set():
                self.executor.spin_once(timeout_sec=0.05)
            if future.done():
                r = future.result().results[0]
                if r.successful:
                    self.sent += 1
                else:
                    self.refused.append(r.reason)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=10.0)
        self.node.destroy_node()
        self.context.try_shutdown()


# ---------------------------------------------------------------------- main
def _table(doc: dict) -> str:
    rows = [f'{"node":<12}{"RSS 1 s in":>11}{"RSS start":>11}{"RSS end":>10}{"growth":>9}'
            f'{"peak start":>12}{"peak end":>10}  [MB]']
    for name, m in doc['memory'].items():
        rows.append(f'{name:<12}{m["rss_first_mb"]:>11.1f}{m["rss_start_mb"]:>11.1f}'
                    f'{m["rss_end_mb"]:>10.1f}{m["growth_mb"]:>+9.2f}{m["hwm_start_mb"]:>12.1f}'
                    f'{m["hwm_end_mb"]:>10.1f}')
    return '\n'.join(rows)


def main(argv=None) -> int:
    from tvsl_control.cli.tvsl_demo import _node, _stop, wait_for_subscribers
    ap = argparse.ArgumentParser(prog='soak', description=__doc__.split('\n')[0])
    ap.add_argument('--scenario', default='paper000')
    ap.add_argument('--duration', type=float, default=600.0, help='simulated seconds')
    ap.add_argument('--output', default='out/soak', help='directory for bag and logs')
    ap.add_argument('--overwrite', action='store_true', help='replace an existing output')
    ap.add_argument('--retarget', type=float, default=0.0, metavar='S',
                    help='every S wall seconds a new target_positions (0: never)')
    ap.add_argument('--sample', type=float, default=1.0, metavar='S', help='sampling period')
    ap.add_argument('--json', metavar='FILE', help='write every number and sample as JSON')
    ap.add_argument('--warmup', type=float, metavar='S',
                    help='wall seconds after arm_sim started before the "start" sample '
                         '(default: 10 %% of the run, at least 5 s)')
    ap.add_argument('--max-growth', type=float, metavar='MB',
                    help='fail if a node grows by more than MB from start to end')
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f'soak: {exc}', file=sys.stderr)
        return 2
    out = Path(args.output)
    if out.exists():
        if not args.overwrite:
            print(f'soak: {out} exists; pass --overwrite to replace it', file=sys.stderr)
            return 2
        shutil.rmtree(out)
    out.mkdir(parents=True)
    if args.json and os.path.lexists(args.json) and not args.overwrite:
        print(f'soak: {args.json} exists; pass --overwrite to replace it', file=sys.stderr)
        return 2
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 80))
    env.setdefault('TVSL_DDS_PROFILE', 'loopback')  # one host: loopback-only
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'TVSL_DDS_PROFILE')})
    domain = int(env['ROS_DOMAIN_ID'])
    T = float(sc.plant.get('sample_time', 0.002))
    steps = int(round(args.duration / T))
    params = ['--params-file', str(sc.path)]
    bag = out / 'bag'
    log = open(out / 'nodes.log', 'w')
    procs, sampler, retarget = {}, None, None
    t_sim = t_sim_end = None
    code = 1
    try:
        procs['recorder'] = _node('mcap_recorder', '-p', f'output:={bag}', env=env, log=log)
        procs['controller'] = _node('smc_controller', *params, env=env, log=log)
        sampler = Sampler({k: p.pid for k, p in procs.items()}, args.sample)
        sampler.start()
        if not wait_for_subscribers(['/smc_controller/reference', '/smc_controller/sliding'],
                                    30.0, name='soak_probe'):
            print('soak: the recorder did not subscribe within 30 s (see nodes.log)',
                  file=sys.stderr)
            return 1
        procs['sim'] = _node('arm_sim', *params, '-p', 'wait_for_subscribers:=2',
                             '-p', f'duration:={args.duration}', env=env, log=log)
        t_sim = time.monotonic() - sampler.t0
        sampler.add('sim', procs['sim'].pid)
        if args.retarget > 0:
            q0 = sc.plant.get('initial_positions')
            target = sc.controller.get('target_positions')
            retarget = Retargeter([q0, target], args.retarget)
            retarget.start()
        try:
            rc = procs['sim'].wait(timeout=max(120.0, 5.0 * args.duration))
        except Exception:  # noqa: BLE001 -- subprocess.TimeoutExpired
            print('soak: arm_sim did not finish in time', file=sys.stderr)
            return 1
        t_sim_end = time.monotonic() - sampler.t0
        if rc != 0:
            print(f'soak: arm_sim exited with {rc} (see {out / "nodes.log"})', file=sys.stderr)
            return 1
        time.sleep(0.3)
        code = 0
    finally:
        try:
            if retarget is not None:
                retarget.stop()
        finally:  # the nodes are stopped whatever happened above
            for name in ('controller', 'recorder', 'sim'):
                if name in procs:
                    _stop(procs[name])
            if sampler is not None:
                sampler.stop()
            log.close()

    wall = t_sim_end - t_sim
    warm = t_sim + (args.warmup if args.warmup is not None else max(5.0, 0.1 * wall))
    # the end sample: one period before arm_sim exited (not one taken while it shuts down)
    memory = {name: memory_report(sampler.samples[name], warm, t_sim_end - args.sample,
                                  t_sim + 1.0)
              for name in NODES if sampler.samples.get(name)}
    socks = {name: sorted(sampler.sockets[name].values(),
                          key=lambda s: (s['proto'], s['port']))
             for name in NODES}
    violations = {name: socket_violations(s, domain) for name, s in socks.items()}
    summary = next((ln.split(']: ', 1)[-1] for ln in (out / 'nodes.log').read_text().splitlines()
                    if '[arm_sim]: finished:' in ln), '')
    m = re.search(r'lockstep, (\d+) re-sends', summary)
    resends = int(m.group(1)) if m else 0
    doc = {'scenario': sc.name, 'duration': args.duration, 'steps': steps, 'domain_id': domain,
           'wall_s': wall, 'arm_sim': summary, 'memory': memory,
           'bag': check_bag(bag, steps, resends), 'sockets': socks,
           'socket_violations': violations,
           'retargets': retarget.sent if retarget else 0,
           'retargets_refused': retarget.refused if retarget else [],
           'samples': {name: sampler.samples[name] for name in sampler.samples}}
    problems = list(doc['bag']['problems'])
    problems += [f'{name}: {v}' for name, vs in violations.items() for v in vs]
    problems += [f'retarget refused: {r}' for r in doc['retargets_refused']]
    if args.max_growth is not None:
        problems += [f'{name}: RSS grew by {m["growth_mb"]:.2f} MB > {args.max_growth:g} MB'
                     for name, m in memory.items() if m['growth_mb'] > args.max_growth]
    doc['problems'] = problems
    news = f', {doc["retargets"]} new targets' if retarget else ''
    print(f'{sc.name}: {args.duration:g} s simulated ({steps} steps) in {wall:.1f} s wall '
          f'time{news}; {summary}')
    print(_table(doc))
    print(f'bag: {doc["bag"].get("counts")}, complete: {doc["bag"].get("complete")}')
    n_socks = {name: len(s) for name, s in socks.items()}
    print(f'sockets (all UDP of Fast DDS unless listed below): {n_socks}')
    for p in problems:
        print(f'problem: {p}')
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1) + '\n')
    return 1 if problems or code else 0


if __name__ == '__main__':
    sys.exit(main())
