"""arm_sim and smc_controller as real processes over DDS (the `ros` fixture: loopback, own domain).

The test process is a ROS participant too (`Probe`): it collects topics, plays a fake plant, and
changes parameters through rclpy's AsyncParameterClient -- what `ros2 param set` uses.
"""
from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg, SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.core.design import tvsl_lines as design
from tvsl_control.core.sim import metrics
from tvsl_control.core.params.tables import CONTROLLER_PARAMS, build_law, defaults
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO

T = 0.002
PAPER000 = str(REPO / 'config' / 'paper000_tvsl.yaml')
PAPER001 = str(REPO / 'config' / 'paper001_dlsmc.yaml')
SIM = 'tvsl_control.nodes.arm_sim'
CTL = 'tvsl_control.nodes.smc_controller'


# ---------------------------------------------------------------------- the test's participant
class Probe:
    """A node of the test process, spun in a thread; create everything before `start()`."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self.subs = {}

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 -- shutdown while waiting
                if not self.context.ok():
                    break
                raise

    def collect(self, msg_type, topic: str) -> list:
        """All messages on `topic`, with their receive time, in a list that fills as they come."""
        got = []
        self.subs[topic] = self.node.create_subscription(
            msg_type, topic, lambda m: got.append((time.monotonic(), m)), QoSProfile(depth=100000))
        return got

    def start(self):
        self._thread.start()
        return self

    def close(self):
        self.context.try_shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


def wait_until(pred, timeout: float, what: str, step: float = 0.01):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(step)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def by_stamp(received) -> dict:
    """{stamp_ns: msg}, first copy of each stamp (lockstep re-sends repeat a stamp)."""
    out = {}
    for _, m in received:
        out.setdefault(stamp_ns(m), m)
    return out


def finish(ros, proc, timeout: float = 60.0) -> tuple[int, str]:
    """Wait for a process that ends by itself; its exit code and output."""
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    out = ros.stop(proc)
    return proc.returncode, out


def summary_numbers(out: str) -> dict:
    line = next(ln for ln in out.splitlines() if ': finished:' in ln or ': stopped:' in ln)
    nums = {'line': line}
    for key, pat in (('steps', r'(\d+) steps'), ('sim', r'sim time ([\d.]+) s'),
                     ('wall', r'wall time ([\d.]+) s'), ('rtf', r'real-time factor ([\d.]+)'),
                     ('rate', r'achieved rate ([\d.]+) Hz'),
                     ('late_mean', r'lateness mean ([\d.]+) ms'),
                     ('late_worst', r'worst ([\d.]+) ms'),
                     ('stale', r'(\d+) steps without a fresh command')):
        m = re.search(pat, line)
        if m:
            nums[key] = float(m.group(1))
    return nums


def designs_logged(out: str) -> dict:
    pat = re.compile(r'design (\S+): e0 = (\S+) rad, A = (\S+) 1/s\^2, t_f = (\S+) s, '
                     r'J = (\S+) rad s\^2, branch (\S+)')
    return {m.group(1): {'e0': float(m.group(2)), 'A': float(m.group(3)),
                         't_f': float(m.group(4)), 'itae': float(m.group(5)),
                         'branch': m.group(6)}
            for m in pat.finditer(out)}


def tvsl_design_cli(e0, v_max, a_max, c_f) -> list:
    fmt = lambda xs: ','.join(repr(float(x)) for x in xs)  # noqa: E731
    res = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.tvsl_design', '--e0', fmt(e0),
                          '--v-max', fmt(v_max), '--a-max', fmt(a_max), '--c-f', fmt(c_f),
                          '--json'], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)['joints']


def start_lockstep_pair(ros, probe, sim_args=(), ctl_args=(), params=PAPER000):
    """The controller first; once the probe has matched its publishers, arm_sim, which holds
    state 0 until the controller and the probe subscribe to joint_states."""
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    sliding = probe.collect(JointState, 'smc_controller/sliding')
    return states, refs, sliding, lambda: _launch(ros, probe, sim_args, ctl_args, params)


def _launch(ros, probe, sim_args, ctl_args, params):
    ctl = ros.start(CTL, '--ros-args', '--params-file', params, *ctl_args)
    for topic in ('smc_controller/reference', 'smc_controller/sliding'):
        wait_until(lambda: probe.subs[topic].get_publisher_count() > 0, 30.0, f'{topic} matched')
    sim = ros.start(SIM, '--ros-args', '--params-file', params, '-p', 'wait_for_subscribers:=2',
                    *sim_args)
    return sim, ctl


# ---------------------------------------------------------------------- 1. lockstep, paper 000
def test_lockstep_paper000_matches_the_in_process_run(ros, probe):
    duration = 6.0
    states, refs, _, launch = start_lockstep_pair(
        ros, probe, sim_args=('-p', f'duration:={duration}'))
    probe.start()
    sim, ctl = launch()
    rc, sim_out = finish(ros, sim)
    N = int(round(duration / T))
    # arm_sim ends once the last state is answered; the probe hears that answer's reference a
    # moment later (a fixed 0.2 s raced a loaded machine)
    if rc == 0:
        wait_until(lambda: refs and stamp_ns(refs[-1][1]) >= N * 2_000_000, 30.0,
                   'the reference of the last state')
    ctl_out = ros.stop(ctl)
    print(sim_out, ctl_out, sep='\n')
    assert rc == 0, sim_out
    summary = summary_numbers(sim_out)
    print(f'lockstep paper 000, T = 2 ms: {summary["line"]}')

    js, rf = by_stamp(states), by_stamp(refs)
    assert sorted(js) == [k * 2_000_000 for k in range(N + 1)], 'every state 0..N, once each'
    # One reference per state. The probe may match the controller's publishers a moment after
    # the controller started answering (DDS discovery), so it can miss the first few; the rest
    # must be there, each with the stamp of its state, and (a set-point) all the same q_d.
    assert set(rf) <= set(js)
    first = min(rf)
    assert sorted(rf) == [s for s in sorted(js) if s >= first]
    print(f'the probe heard {len(rf)} of {len(js)} references (first at {first * 1e-9:g} s)')
    assert len(rf) > 0.8 * len(js)
    stamps = sorted(js)
    t = np.array(stamps) * 1e-9
    q = np.array([js[s].position for s in stamps])
    dq = np.array([js[s].velocity for s in stamps])
    effort = np.array([js[s].effort for s in stamps])
    ref_q = np.array([rf[s].position for s in sorted(rf)])
    ref_dq = np.array([rf[s].velocity for s in sorted(rf)])
    np.testing.assert_array_equal(ref_q, np.broadcast_to(ref_q[0], ref_q.shape))
    np.testing.assert_array_equal(ref_dq, 0.0)
    q_d = np.broadcast_to(ref_q[0], q.shape)
    dq_d = np.zeros_like(dq)
    assert list(js[0].name) == ['joint1', 'joint2']

    ref = load_scenario(PAPER000).simulate(duration=duration)
    j_ros = metrics.evaluate(t, q, dq, q_d, dq_d).itae
    j_sim = ref.metrics().itae
    print(f'ITAE over DDS {j_ros}, in-process {j_sim}')
    np.testing.assert_allclose(j_ros, j_sim, rtol=5e-3)
    # the streams: same sampled loop, so nearly identical (sgn(s) may flip at |s| ~ 1e-16)
    err_q = np.max(np.abs(q - ref.q))
    print(f'max |q_DDS - q_in-process| = {err_q:.3g} rad')
    assert err_q < 1e-9
    np.testing.assert_allclose(q_d, ref.q_d, atol=1e-12)
    np.testing.assert_allclose(effort[0], 0.0)
    np.testing.assert_allclose(effort[1:], ref.u[:-1], atol=1e-9)

    logged = designs_logged(ctl_out)
    sc = load_scenario(PAPER000).controller
    cli = tvsl_design_cli(q[0] - q_d[0], sc['tvsl.v_max'], sc['tvsl.a_max'], sc['tvsl.c_f'])
    assert list(logged) == ['joint1', 'joint2'], ctl_out
    for name, want in zip(('joint1', 'joint2'), cli):
        got = logged[name]
        assert got['branch'] == want['branch']
        for key in ('A', 't_f', 'itae'):
            assert got[key] == pytest.approx(want[key], rel=1e-7), (name, key)
    # the values NOTES.md quotes for the paper's example
    assert logged['joint1']['A'] == pytest.approx(1.1072, abs=1e-4)
    assert logged['joint2']['A'] == pytest.approx(3.8197, abs=1e-4)


# ---------------------------------------------------------------------- 2. real time
KEPT_UP = 12  # fresh steps in a row after which a real-time state must be on its line


def test_real_time_discrete_tvsl_keeps_eq12(ros, probe):
    horizon = 5.0  # s of motion after the controller's first answer (discovery may take ~3 s)
    # T = 10 ms, not paper 000's 2 ms: the discrete TVSL steers the next sample onto the line
    # (deadbeat), which assumes the answer to state k is held over [k, k+1]. Answers that are
    # late by more than T again and again (a controller starved on a loaded 2-core machine) put
    # a one-step delay into that loop, and with it the loop diverges (in-process: every answer
    # 1.05-2.45 T late -> non-finite within 3 s; seen at T = 2 ms with two busy loops). At 10 ms
    # a hiccup must last 10 ms to make an answer late; the law's own accuracy at 10 ms is still
    # far inside what is asserted (in-process ITAE within 0.23 % of eq. 12, |s| < 8.5e-4 rad/s
    # from the third step on). 500 Hz / 1 kHz real time: make bench.
    period = 0.01  # s
    period_ns = int(round(period * 1e9))
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    probe.start()
    # arm_sim first, and the controller once the probe hears it: the probe then has every state
    # of the motion (which starts, brakes off, with the controller's first answer)
    # command_timeout: on a loaded machine the controller (or arm_sim's command callback) can
    # be starved for longer than the default 0.1 s, and arm_sim would then apply zero torque for
    # a while: a fault run (test_real_time_command_timeout_applies_zero_torque,
    # test_reliability), not the tracking this test is about. Here a starved controller's last
    # command is held, as a late one is.
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                    '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                    '-p', f'sample_time:={period}', '-p', 'command_timeout:=1000000',
                    # the ideal loop this test is about (each answer held over its own period);
                    # test_command_delay covers 'arrival' and 'next_period'
                    '-p', 'command_timing:=sample')
    ctl = None
    try:
        wait_until(lambda: states, 30.0, 'joint_states in real time')
        ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'law:=tvsl_discrete',
                        '-p', f'sample_time:={period}')
        wait_until(lambda: refs, 30.0, 'the first answer of the controller')
        t_ref = stamp_ns(refs[0][1])
        end = t_ref + (horizon + 0.1) * 1e9
        wait_until(lambda: states and stamp_ns(states[-1][1]) > end, 30.0,
                   f'{horizon} s of motion')
    except AssertionError:
        sim_out = ros.stop(sim)
        print(sim_out, ctl and ros.stop(ctl), sep='\n')
        if 'diverged' in sim_out:
            pytest.fail('the discrete TVSL diverged in real time: answers late by more than '
                        'one period again and again (CPU contention) put a one-step delay into '
                        'its deadbeat step; see the summary above for the stale-command count')
        raise
    sim_out = ros.stop(sim)
    ctl_out = ros.stop(ctl)
    print(sim_out, ctl_out, sep='\n')
    assert sim.returncode == 0 and ctl.returncode == 0
    s = summary_numbers(sim_out)
    # achieved rate and lateness are what the machine gave us: printed, measured by make bench
    # (BENCHMARKS.md, "Real time through DDS"), not asserted here
    print(f'real time, T = {period * 1e3:g} ms: achieved {s["rate"]:.1f} Hz, lateness mean '
          f'{s["late_mean"]:.3f} ms, worst {s["late_worst"]:.3f} ms, '
          f'{s["stale"]:.0f} steps without a fresh command')

    m = re.search(r'motion start at stamp ([\d.]+) s', ctl_out)
    assert m, ctl_out
    t0_ns = int(round(float(m.group(1)) * 1e9))
    assert t0_ns <= t_ref
    js = by_stamp(states)
    stamps = [k for k in sorted(js) if t0_ns <= k <= t0_ns + horizon * 1e9 + 1]
    expected = int(round(horizon / period)) + 1
    missing = sorted(set(range(t0_ns, stamps[-1] + 1, period_ns)) - set(stamps))
    print(f'the probe missed {len(missing)} of {expected} states: {missing[:10]}')
    assert len(stamps) == expected, 'the probe heard every state'
    t = (np.array(stamps) - t0_ns) * 1e-9
    q = np.array([js[k].position for k in stamps])
    dq = np.array([js[k].velocity for k in stamps])
    effort = np.array([js[k].effort for k in stamps])
    # brakes on until the first command: the motion starts at rest at q(0)
    np.testing.assert_allclose(q[0], js[min(js)].position)
    np.testing.assert_allclose(dq[0], 0.0)
    sc = load_scenario(PAPER000).with_overrides(
        controller={'law': 'tvsl_discrete', 'sample_time': period}).controller
    q_d = np.array(sc['target_positions'])
    lines = design.design_lines(q[0] - q_d, sc['tvsl.v_max'], sc['tvsl.a_max'], sc['tvsl.c_f'])
    got = metrics.evaluate(t, q, dq, q_d, np.zeros(2)).itae
    want = [design.itae(d.A, d.e0, d.c_f, t[-1]) for d in lines]
    print(f'ITAE real time {got}, eq. 12 {want} (horizon {t[-1]:.3f} s)')
    # The ITAE against eq. (12). Steps of the motion over which the plant held the torque of
    # the step before (no fresh answer within the period: effort equal to the step before's;
    # two answers of the law on different states are never equal to the bit):
    stale = int(np.sum(np.all(effort[2:] == effort[1:-1], axis=1)))
    # ... and the first step, if the first answer missed it (the brakes held over it: the
    # motion then starts a period late, and the law's lines with it)
    stale += int(not np.any(effort[1]))
    ratio = np.asarray(got) / np.asarray(want)
    print(f'{stale} steps of the motion held a stale command (first step braked: '
          f'{not np.any(effort[1])}); ITAE / eq. (12) = {ratio}')
    assert np.all(np.isfinite(got)), got
    if stale == 0:
        # every answer held over its own period: the ideal discrete loop, whose ITAE in-process
        # at T = 10 ms is within 0.03 % / 0.17 % of eq. (12) (same scenario, 5 s); the real-time
        # plant integrates the same steps, so the 2 % holds with a wide margin
        np.testing.assert_allclose(ratio, 1.0, atol=0.02)
    # With stale steps there is no ITAE bound to assert: a controller the host stalls for
    # 0.33 s (seen in a CI run; reproduced with SIGSTOP) leaves the plant holding one torque
    # over 33 steps, which puts joint 2 -- whose error is small late in the motion -- at 4-10x
    # its eq. (12) ITAE, however good the law. What a stall cannot break is asserted instead,
    # per step on the recorded data:
    # (1) the plant only ever held answers of the controller, and every answer is exactly the
    #     core discrete TVSL on the states the controller answered, fed the torque arm_sim
    #     reported as applied. The law's memory is the whole motion (the inertia estimate is a
    #     fit over every step, the hold length forgets slowly), so the replay needs exactly the
    #     states the controller answered. ~/reference carries each answered state's stamp; the
    #     probe can miss the first few (its reader is matched a moment after the controller's
    #     first answer), and the controller's own count says how many it answered: the missing
    #     ones are then the states before the first heard answer.
    counts = re.search(r'answered (\d+) states, (\d+) duplicate stamps, .*?(\d+) state timeouts',
                       ctl_out)
    assert counts, ctl_out
    n_answered, n_dup, n_timeouts = map(int, counts.groups())
    assert n_dup == 0, 'real time: arm_sim never re-sends a state'

    def accounted():
        heard = sorted(by_stamp(refs))
        before = [k for k in sorted(js) if t0_ns <= k < heard[0]]
        return heard, before, n_answered in (len(heard), len(heard) + len(before))

    deadline = time.monotonic() + 2.0  # the last answers may still be on their way
    while not accounted()[2] and time.monotonic() < deadline:
        time.sleep(0.05)
    heard, before, ok = accounted()
    assert ok, (f'the controller answered {n_answered} states, the probe heard {len(heard)} '
                f'answers and {len(before)} states before the first: which states were '
                'answered is unknown')
    answered = heard if len(heard) == n_answered else before + heard
    print(f'{n_answered} answers, {len(answered) - len(heard)} of them before '
          f'the probe heard the first; {n_timeouts} state timeouts')
    law = build_law(sc, q_start=q[0])
    law.start(0.0, q[0], dq[0])
    row = {k: i for i, k in enumerate(stamps)}
    timeout_ns = int(defaults(CONTROLLER_PARAMS)['state_timeout']) * period_ns
    u, hold_after = {}, {}
    prev = None
    for k in answered:
        if k not in row:
            break  # past the horizon
        i = row[k]
        if n_timeouts and prev is not None and k - prev > timeout_ns:
            law.reset_observer()  # the node does so at the first state after a state timeout
        u[k] = law.step((k - t0_ns) * 1e-9, q[i], dq[i], effort[i]).u
        hold_after[k] = law.hold.value
        prev = k
    order = sorted(u)
    held_from = {}  # state row -> stamp of the answer held over the step before it
    j = -1
    for i in range(1, len(stamps)):
        while j + 1 < len(order) and order[j + 1] < stamps[i]:
            j += 1
        if j < 0 or (i == 1 and not np.any(effort[1])):
            continue  # braked: no answer yet (the first one missed the first step)
        k = next((c for c in reversed(order[:j + 1])
                  if np.allclose(effort[i], u[c], rtol=0.0, atol=1e-9)), None)
        assert k is not None, (f'state at {(stamps[i] - t0_ns) * 1e-9:.3f} s: applied {effort[i]} '
                               'is no answer of the controller to an earlier state')
        held_from[i] = k
    held = list(held_from.values())
    assert len(held) >= len(stamps) - 2
    assert held == sorted(held), 'commands were applied in the order they were answered'
    # (2) once the loop keeps up -- the answer to each state held over the step after it, for
    #     KEPT_UP steps in a row, and the law's measured hold length back to one period (after
    #     a hold of L periods it steers over L periods, delay.HoldLength: a 33-period stall
    #     takes ~60 periods to be forgotten) -- the state lies near the moving line,
    #     s = de + c(t) e ~ 0, up to the observer's rejection of d(t): that is eq. (7), whose
    #     ITAE is eq. (12). Bound 2e-2 rad/s: in-process at T = 10 ms |s| <= 3.6e-3 / 9.4e-3
    #     from the 6th step on (the default gains are per step: at a 10 ms period d(t) is
    #     rejected 5x slower than at 2 ms); a stale stretch puts s at 0.03-1 rad/s, and the
    #     observer's 6-sample window carries that excursion for ~7 steps.
    #     The lines are the law's: a first answer that missed its period moved them a
    #     period later (tvsl_discrete's late start), which the replay did too.
    A = np.array([d.A for d in lines])
    t_f = np.array([d.t_f for d in lines])
    t_l = np.maximum(t - law.late_starts * period, 0.0)[:, None]
    c = np.where(t_l < t_f, A * t_l, np.array(sc['tvsl.c_f']))
    s_line = dq + c * (q - q_d)
    fresh = {i for i, k in held_from.items() if k == stamps[i - 1] and hold_after[k] < 1.05}
    clean = [i for i in sorted(fresh) if all(i - m in fresh for m in range(1, KEPT_UP))]
    worst = np.abs(s_line[clean]).max(axis=0)
    print(f'{len(fresh)} of {len(stamps) - 1} steps held the answer to the state before with '
          f'the hold length back to one period, {len(clean)} after {KEPT_UP} such steps in a '
          f'row: max |s| there {worst} rad/s (all steps: {np.abs(s_line).max(axis=0)})')
    assert len(clean) >= 100, 'too few steps the loop kept up with to check the line'
    assert np.all(worst < 2e-2), worst


# ---------------------------------------------------------------------- 3. live parameters
class Params:
    def __init__(self, probe, node_name: str):
        self.client = AsyncParameterClient(probe.node, node_name)

    def _wait(self, future, timeout=10.0):
        wait_until(future.done, timeout, 'a parameter service answer')
        return future.result()

    def set(self, name, value, type_=None):
        """The set's result. Its answer can be lost as a read's can (`get`); a set is not sent
        twice blindly (a second target_positions is a second motion): the value read back says
        whether it was taken, and only a set that was not is sent again (refused again, if it
        was refused: with the node's own reason)."""
        p = Parameter(name, value=value) if type_ is None else Parameter(name, type_, value)
        future = self.client.set_parameters([p])
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        if future.done():
            return future.result().results[0]
        now = self.value(name)
        if now == (value if isinstance(value, (str, bool, int, float)) else list(value)):
            return SetParametersResult(successful=True, reason='(answer lost; value read back)')
        return self._wait(self.client.set_parameters([p])).results[0]

    def read(self, request, tries: int = 3):
        """The answer to a read-only call (`request()` sends it and returns its future), asked
        again up to `tries` times, 5 s apart: a service sends its answer once, and drops it when
        the client's reply reader is not matched yet ("failed to send response (timeout)")."""
        for _ in range(tries - 1):
            future = request()
            deadline = time.monotonic() + 5.0
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if future.done():
                return future.result()
        return self._wait(request())

    def get(self, name):
        v = self.read(lambda: self.client.get_parameters([name])).values[0]
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=v))

    def names(self, prefixes=(), depth=0):
        return list(self.read(lambda: self.client.list_parameters(list(prefixes), depth))
                    .result.names)

    def describe(self, names):
        return self.read(lambda: self.client.describe_parameters(list(names))).descriptors

    def value(self, name):
        v = self.get(name).value
        return v if isinstance(v, (str, bool, int, float)) else list(v)


def gains_after(sliding, since: float) -> list:
    return [tuple(m.effort) for when, m in list(sliding) if when > since]


def test_live_parameters(ros, probe):
    states, refs, sliding, launch = start_lockstep_pair(
        ros, probe, sim_args=('-p', 'duration:=0.0'), ctl_args=('-p', 'state_timeout:=1000000'))
    motions = probe.collect(JointState, 'smc_controller/motion')
    params = Params(probe, 'smc_controller')
    probe.start()
    sim, ctl = launch()
    wait_until(lambda: len(sliding) > 200, 30.0, 'the motion to run')
    assert params.client.wait_for_services(timeout_sec=10.0)
    assert tuple(sliding[-1][1].effort) == (0.3, 0.4)

    def newest(received):
        return max(received, key=lambda wm: stamp_ns(wm[1]))[1]

    def wait_for_gain(g):
        wait_until(lambda: tuple(newest(sliding).effort) == g, 10.0, f'gains {g}')

    # descriptors as `ros2 param describe` shows them: type, unit, range, read-only
    d = params.describe(['sample_time', 'tvsl.gamma', 'state_timeout', 'law'])
    assert d[0].type == Parameter.Type.DOUBLE.value and d[0].read_only and '[s]' in d[0].description
    assert (d[0].floating_point_range[0].from_value, d[0].floating_point_range[0].to_value) == \
        (1e-5, 1.0)
    assert d[1].type == Parameter.Type.DOUBLE_ARRAY.value and not d[1].read_only
    assert '[N m]' in d[1].description and d[1].floating_point_range[0].from_value == 0.0
    assert (d[2].integer_range[0].from_value, d[2].integer_range[0].to_value) == (1, 1000000)
    assert d[3].read_only and 'tvsl_discrete' in d[3].description

    # valid: an INTEGER_ARRAY for a double array (`ros2 param set ... tvsl.gamma "[1, 2]"`)
    r = params.set('tvsl.gamma', [1, 2], Parameter.Type.INTEGER_ARRAY)
    assert r.successful, r.reason
    wait_for_gain((1.0, 2.0))
    got = params.get('tvsl.gamma')
    assert got.type_ == Parameter.Type.DOUBLE_ARRAY and list(got.value) == [1.0, 2.0]

    # valid: an INTEGER for a double; a mixed YAML list (sent as STRING by ros2 param set)
    r = params.set('model_scale.inertia', 1, Parameter.Type.INTEGER)
    assert r.successful, r.reason
    assert params.get('model_scale.inertia').value == 1.0
    r = params.set('tvsl.gamma', '[0.5, 1]', Parameter.Type.STRING)
    assert r.successful, r.reason
    wait_for_gain((0.5, 1.0))

    # invalid ones are refused with the rule, and the old value stays and keeps running
    refused = {
        'tvsl.gamma': ([-0.3, 0.4], r'tvsl\.gamma.*>= 0'),
        'tvsl.c_f': ([1.0, 2.0, 3.0], r'tvsl\.c_f has 3 values, expected 1 or one per joint'),
        'model': ('scara_3dof', r'read-only'),
        'law': ('dlsmc', r'read-only'),
        'model_scale.inertia': (-1.0, r'model_scale\.inertia.*(Min|>= 0)'),
        'tvsl.form': ('sideways', r"tvsl\.form.*one of"),
    }
    for name, (value, reason) in refused.items():
        before = params.value(name)
        r = params.set(name, value)
        assert not r.successful, name
        assert re.search(reason, r.reason), (name, r.reason)
        assert params.value(name) == before, name
    # the probe may lag behind: judge by the stamp reached now plus some margin
    horizon = stamp_ns(newest(states)) + 100 * 2_000_000
    wait_until(lambda: stamp_ns(newest(sliding)) > horizon, 10.0, 'more states')
    assert tuple(newest(sliding).effort) == (0.5, 1.0), 'the old law still runs'

    # a new target starts a new motion at the next state
    r = params.set('target_positions', [0.5, 0.2])
    assert r.successful, r.reason
    wait_until(lambda: tuple(newest(refs).position) == (0.5, 0.2), 10.0, 'the new target')

    ctl_out = ros.stop(ctl, signal.SIGTERM)
    sim_out = ros.stop(sim)
    print(ctl_out, sim_out, sep='\n')
    assert ctl.returncode == 0 and sim.returncode == 0
    assert ctl_out.count('motion start at stamp') == 2
    assert 'answered' in ctl_out and 'Traceback' not in ctl_out + sim_out
    # each accepted change took effect at one state and stayed: old gains before it, new from it
    gain = {stamp_ns(m): tuple(m.effort) for _, m in sliding}
    swaps = [int(round(float(x) * 1e9)) for x in
             re.findall(r'retuned law in use from the state at stamp ([\d.]+) s', ctl_out)]
    assert len(swaps) == 3, ctl_out  # gamma, model_scale.inertia, gamma
    seq = [gain[k] for k in sorted(gain)]
    first_new = min(k for k, g in gain.items() if g == (1.0, 2.0))
    assert first_new == swaps[0] and gain[swaps[0] - 2_000_000] == (0.3, 0.4)
    assert seq == sorted(seq, key=[(0.3, 0.4), (1.0, 2.0), (0.5, 1.0)].index), 'no going back'
    first_last = min(k for k, g in gain.items() if g == (0.5, 1.0))
    assert first_last == swaps[2]
    # ~/motion: one message per motion start, at the stamp of its t = 0 state, e(0) = q - q_d
    ref_at, state_at = by_stamp(refs), by_stamp(states)
    starts = [min(ref_at), min(k for k, m in ref_at.items() if tuple(m.position) == (0.5, 0.2))]
    assert [stamp_ns(m) for _, m in motions] == starts
    for (_, m), k in zip(motions, starts):
        assert list(m.name) == ['joint1', 'joint2']
        # exact: the controller subtracts the same doubles the two topics carry
        assert list(m.position) == (np.array(state_at[k].position)
                                    - np.array(ref_at[k].position)).tolist()
        assert list(m.velocity) == (np.array(state_at[k].velocity)
                                    - np.array(ref_at[k].velocity)).tolist()


# ---------------------------------------------------------------------- 4. joint order
def publish_until_answered(pub, commands, msg, timeout: float = 30.0) -> int:
    """Publish `msg` every 0.2 s (as arm_sim re-sends a pending state) until `commands` grows;
    the index of the first new command."""
    n = len(commands)
    deadline = time.monotonic() + timeout
    while len(commands) == n:
        pub.publish(msg)
        until = time.monotonic() + 0.2
        while len(commands) == n and time.monotonic() < until:
            time.sleep(0.001)
        assert time.monotonic() < deadline, 'the controller never answered'
    return n


def joint_state(ns: int, names, q, dq) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    m.name = list(names)
    m.position = [float(x) for x in q]
    m.velocity = [float(x) for x in dq]
    return m


def test_joint_order_by_name_and_bad_states(ros, probe):
    sc = load_scenario(PAPER001)
    commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
    pub = probe.node.create_publisher(JointState, 'joint_states', QoSProfile(depth=10))
    params = Params(probe, 'smc_controller')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER001,
                    '-p', 'state_timeout:=1000000')
    names = ('joint1', 'joint2', 'joint3')
    rev = tuple(reversed(names))

    def ask(ns, q, dq, order=rev):
        """Publish a state (reversed names) and wait for its answer, re-sending like arm_sim."""
        q, dq = np.asarray(q), np.asarray(dq)
        perm = [names.index(j) for j in order]
        publish_until_answered(pub, commands, joint_state(ns, order, q[perm], dq[perm]))
        return np.array(commands[-1][1].data)

    def no_answer(msg):
        n = len(commands)
        pub.publish(msg)
        time.sleep(0.15)
        assert len(commands) == n, 'a bad state was answered'

    law = build_law(sc.controller)
    q0, dq0 = np.array([0.3, -0.3, 0.1]), np.zeros(3)
    law.start(0.0, q0, dq0)
    rng = np.random.default_rng(1)
    q, dq = q0, dq0
    for k in range(41):
        ns = k * 2_000_000
        if k == 31:
            continue  # stamp used by the wild state
        u = ask(ns, q, dq)
        want = law.step(ns * 1e-9, q, dq).u
        np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
        q = q + T * dq
        dq = dq + rng.normal(0.0, 0.05, 3)
        if k == 30:  # a finite state the law cannot answer finitely: the last safe command
            ns = (k + 1) * 2_000_000
            wild = np.array([1e200, 0.0, 0.0])
            assert not np.isfinite(law.step(ns * 1e-9, q, wild).u).all()
            np.testing.assert_array_equal(ask(ns, q, wild), u)
            continue
        if k == 20:  # bad states in between: none is answered, the motion goes on
            last = joint_state(ns, rev, q, dq)
            no_answer(last)                               # same stamp as the answered one
            no_answer(joint_state(ns - 2_000_000, rev, q, dq))  # older
            no_answer(joint_state(ns + 1, rev, [math.nan, 0, 0], dq))
            no_answer(joint_state(ns + 1, ('joint3', 'joint1'), q[:2], dq[:2]))
            no_answer(joint_state(ns + 1, ('joint1', 'joint1', 'joint3'), q, dq))
            bad = joint_state(ns + 1, rev, q, dq)
            bad.velocity = [0.0]
            no_answer(bad)

    # dsmc.h with 1 - h T <= 0 is refused; the old value stays and the old law keeps running
    assert params.client.wait_for_services(timeout_sec=10.0)
    r = params.set('dsmc.h', [600.0, 2.0, 2.0])
    assert not r.successful and '1 - h T' in r.reason, r.reason
    assert list(params.get('dsmc.h').value) == [2.0, 2.0, 2.0]
    ns = 41 * 2_000_000
    np.testing.assert_allclose(ask(ns, q, dq), law.step(ns * 1e-9, q, dq).u, rtol=1e-12)

    out = ros.stop(ctl)
    print(out)
    m = re.search(r'answered (\d+) states, (\d+) duplicate stamps, dropped (.*), (\d+) non-', out)
    assert m, out
    assert int(m.group(1)) == 42 and int(m.group(2)) >= 1 and int(m.group(4)) == 1
    for why in ('stamp older', 'non-finite position', 'missing joints', 'duplicate joint names',
                'array lengths'):
        assert why in m.group(3), m.group(3)


# ---------------------------------------------------------------------- divergence, bad commands
def test_bad_commands_are_dropped_and_a_joint_rests_on_its_end_stop(ros, probe):
    states = probe.collect(JointState, 'joint_states')
    pub = probe.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                      QoSProfile(depth=10))
    probe.start()
    # arm_sim keeps only the newest command (depth 1): a stall of it between two bad commands
    # would leave one uncounted, so here it keeps 10 (the standard qos_overrides, as a user
    # would set them)
    sim = ros.start(SIM, '--ros-args', '-p', 'model:=scara_3dof', '-p', 'lockstep:=true',
                    '-p', 'initial_positions:=[0.0, 0.0, 0.5]', '-p', 'effort_limits:=[50.0]',
                    '-p', 'duration:=0.4',
                    '-p', 'qos_overrides./effort_controller/commands.subscription.depth:=10')
    wait_until(lambda: states, 30.0, 'state 0')
    wait_until(lambda: pub.get_subscription_count() > 0, 10.0, 'arm_sim to subscribe')
    for data in ([1.0, 2.0], [0.0, math.nan, 0.0], [math.inf, 0.0, 0.0]):
        pub.publish(Float64MultiArray(data=data))
    pub.wait_for_all_acked(Duration(seconds=10))
    time.sleep(0.3)  # what a bad command would have stepped would be out by now
    assert len(by_stamp(states)) == 1, 'a bad command advanced the simulation'
    for _ in range(2000):  # joint 3 pushed up at the 50 N limit: into its stop at 1 m
        if sim.poll() is not None:
            break
        n = len(states)
        pub.publish(Float64MultiArray(data=[0.0, 0.0, 500.0]))
        wait_until(lambda: len(states) > n or sim.poll() is not None, 5.0, 'a step')
    rc, out = finish(ros, sim, timeout=10.0)
    print(out)
    # the URDF's limit is an end stop, not divergence (issue 25): the run goes on to its end
    assert rc == 0, out
    assert 'dropped a command with 2 values, expected 3' in out
    assert re.search(r'(?<!\d)3 bad commands dropped', out), out
    assert 'joint3 reached its upper limit 1 m' in out and 'Traceback' not in out
    js = by_stamp(states)
    assert sorted(js) == [k * 2_000_000 for k in range(201)]
    assert all(math.isfinite(x) for m in js.values() for x in m.position)
    z = np.array([js[k].position[2] for k in sorted(js)])
    dz = np.array([js[k].velocity[2] for k in sorted(js)])
    # 0.5 m at ~90 m/s^2 takes ~0.1 s; from then on it rests on the stop, pushed into it
    stop = np.flatnonzero(z == 1.0)
    assert z.max() == 1.0 and stop.size > 100 and np.all(z[stop[0]:] == 1.0), z
    assert np.all(dz[stop[0]:] == 0.0), 'an inelastic stop: no velocity into the limit'
    m = re.search(r'steps ended on an end stop: joint3 (\d+)', out)
    assert m and int(m.group(1)) == stop.size, out
    efforts = {m.effort[2] for m in js.values() if m.effort}
    assert max(efforts) == 50.0, 'effort_limits saturate the applied force'


def test_real_time_command_timeout_applies_zero_torque(ros, probe):
    states = probe.collect(JointState, 'joint_states')
    pub = probe.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                      QoSProfile(depth=10))
    probe.start()
    sim = ros.start(SIM, '--ros-args', '-p', 'lockstep:=false', '-p', 'command_timeout:=25',
                    '-p', 'initial_positions:=[0.0, 0.0]',
                    '-p', 'command_timing:=sample')  # whole-step efforts: the runs below
    wait_until(lambda: states, 30.0, 'joint_states')
    wait_until(lambda: pub.get_subscription_count() > 0, 10.0, 'arm_sim to subscribe')
    held = len(states)
    wait_until(lambda: len(states) >= held + 50, 30.0, '50 states before any command')
    # brakes on until the first command: the arm has not moved
    assert all(tuple(m.position) == (0.0, 0.0) for _, m in states[held:])
    cmd = [10.0, 3.0]
    pub.publish(Float64MultiArray(data=cmd))
    n = len(states)  # 150 periods without a command: zero torque after 25
    wait_until(lambda: len(states) >= n + 150, 30.0, '150 periods without a command')
    for _ in range(50):
        pub.publish(Float64MultiArray(data=cmd))
        time.sleep(0.002)
    time.sleep(0.02)  # less than the timeout
    out = ros.stop(sim, signal.SIGTERM)
    print(out)
    assert sim.returncode == 0, out
    # once per timeout, and once when commands return (a stall of this process could add one)
    assert 1 <= out.count('no command for 25 periods (0.05 s): applying zero torque') <= 2, out
    assert 1 <= out.count('commands are back') <= 2, out
    efforts = [tuple(m.effort) for m in by_stamp(states).values()]
    runs = [efforts[0]]
    for e in efforts[1:]:
        if e != runs[-1]:
            runs.append(e)
    assert runs[:4] == [(0.0, 0.0), (10.0, 3.0), (0.0, 0.0), (10.0, 3.0)], runs
    assert 'achieved rate' in out and 'worst' in out


# ---------------------------------------------------------------------- 5. bad parameter files
def test_typo_in_a_params_file_exits_2_naming_it(ros, tmp_path):
    doc = yaml.safe_load(open(PAPER000))
    doc['smc_controller']['ros__parameters']['tvsl']['gama'] = [0.3, 0.4]
    doc['arm_sim']['ros__parameters']['sample_tme'] = 0.002
    bad = tmp_path / 'typo.yaml'
    bad.write_text(yaml.safe_dump(doc))
    value = tmp_path / 'value.yaml'
    doc = yaml.safe_load(open(PAPER000))
    doc['smc_controller']['ros__parameters']['dsmc'] = {'h': [2.0, 2.0]}
    doc['smc_controller']['ros__parameters']['tvsl']['v_max'] = [2.0, -1.0]
    value.write_text(yaml.safe_dump(doc))
    cases = [
        (CTL, bad, "unknown parameter 'tvsl.gama' (did you mean 'tvsl.gamma'?)"),
        (SIM, bad, "unknown parameter 'sample_tme' (did you mean 'sample_time'?)"),
        (CTL, value, 'tvsl.v_max = [2.0, -1.0] must be > 0'),
    ]
    procs = [(ros.start(mod, '--ros-args', '--params-file', str(path)), text)
             for mod, path, text in cases]
    for proc, text in procs:
        rc, out = finish(ros, proc, timeout=30.0)
        print(out)
        assert rc == 2, out
        assert 'Traceback' not in out
        lines = [ln for ln in out.splitlines() if text in ln]
        assert len(lines) == 1, out
