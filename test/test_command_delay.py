"""arm_sim's ``command_delay`` and ``command_timing`` (issue 10, the plant side).

arm_sim runs as a separate process over DDS (the `ros` fixture: loopback, a domain of its own).
The test process plays the controller (`FakeController`): it answers each joint_states stamp
once with a torque that is a function of the stamp alone (`answer`), so an applied torque says
which state it answered. Lockstep runs are held to a reference integrated here with the plant
step of tvsl_control.core.sim.integrate and the commands shifted by d; real-time runs to what
arm_sim reports in its timing file (TVSL_TIMING_FILE: when each command arrived and where it
took effect) and to the published states and efforts.
"""
from __future__ import annotations

import math
import re
import signal
import time
from collections import defaultdict

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.core.sim import integrate
from tvsl_control.core.sim.command_timing import (CommandSchedule, DelayStats, Piece,
                                              effect_instant)
from tvsl_control.core.params.tables import PLANT_PARAMS, build_plant, defaults
from tvsl_control.nodes import executor

from test_nodes import Params, Probe, by_stamp, finish, stamp_ns, wait_until

T = 0.002
T_NS = 2_000_000
SIM = 'tvsl_control.nodes.arm_sim'
SUBSTEPS = defaults(PLANT_PARAMS)['substeps']
# the planar arm under gravity, a disturbance (evaluated at each piece's start time)
PLANT = {'initial_positions': [0.3, -0.5], 'disturbance.amplitude': [0.3, 0.4],
         'disturbance.frequency': [10.0, 5.0], 'disturbance.phase': [0.0, 0.0]}
# one bin of arm_sim's delay histogram (T / 1000) plus the 1 us of its printed figure
DELAY_RESOLUTION = T / 1000 + 0.5e-6
MIN_CHECKED = 500  # steps of a real-time run checked against the plant step (of ~1000-2000)


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


def answer(stamp: int) -> tuple:
    """The controller's torque [N m] for the state stamped `stamp` [ns]: joint 1's is strictly
    increasing in the stamp, so it identifies the state answered."""
    t = stamp * 1e-9
    return (1.0 + t, 0.5 * math.sin(9.0 * t))


def ros_params(values: dict) -> list:
    out = []
    for name, v in values.items():
        text = ('true' if v else 'false') if isinstance(v, bool) else \
            f'[{", ".join(repr(float(x)) for x in v)}]' if isinstance(v, list) else str(v)
        out += ['-p', f'{name}:={text}']
    return out


class FakeController:
    """Answers each joint_states stamp once (a lockstep re-send of an answered stamp is not
    answered again), once arm_sim's command subscription is matched; every `skip_every`-th
    state is left unanswered. It takes states as smc_controller does (depth 1, best effort:
    the newest state, not a backlog) and keeps every state on a second, deep subscription."""

    def __init__(self, probe, skip_every: int = 0):
        node = probe.node
        self.pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                         QoSProfile(depth=10))
        self.states = []  # (receive time, msg)
        self.sent = {}  # stamp -> answer (None: skipped)
        self.by_answer = {}  # answer -> stamp
        self.skip_every = skip_every
        self._seen = 0
        node.create_subscription(JointState, 'joint_states',
                                 lambda m: self.states.append((time.monotonic(), m)),
                                 QoSProfile(depth=100000))
        node.create_subscription(JointState, 'joint_states', self._on_state, executor.state_qos())

    def _on_state(self, msg) -> None:
        k = stamp_ns(msg)
        if k in self.sent or self.pub.get_subscription_count() == 0:
            return
        self._seen += 1
        if self.skip_every and self._seen % self.skip_every == 0:
            self.sent[k] = None
            return
        u = answer(k)
        self.sent[k], self.by_answer[u] = u, k
        self.pub.publish(Float64MultiArray(data=list(u)))


SUMMARY = re.compile(r'command delay \((\w+), command_delay (\d+)\): median ([\d.]+|n/a)'
                     r'(?: ms)?, p99 ([\d.]+|n/a)(?: ms)? over (\d+) commands, (\d+) of (\d+) '
                     r'steps missed their period')


def delay_summary(out: str) -> dict:
    m = SUMMARY.search(out)
    assert m, out
    ms = lambda s: math.nan if s == 'n/a' else float(s) * 1e-3  # noqa: E731
    return {'timing': m.group(1), 'delay': int(m.group(2)), 'median': ms(m.group(3)),
            'p99': ms(m.group(4)), 'commands': int(m.group(5)), 'missed': int(m.group(6)),
            'steps': int(m.group(7))}


# ---------------------------------------------------------------------- the core rules
def test_schedule_brakes_for_d_steps_then_holds_the_answer_to_k_minus_d():
    s = CommandSchedule(T, delay=2)
    got = []
    for k in range(5):
        s.add(k, 0.0, np.array([float(k)]))
        pieces, delays = s.take(k)
        assert len(pieces) == 1 and pieces[0].length == T
        got.append(None if pieces[0].u is None else pieces[0].u[0])
        assert delays == ([] if k < 2 else [2 * T])
    assert got == [None, None, 0.0, 1.0, 2.0]


def test_effect_instants_and_pieces_of_a_step():
    assert effect_instant('arrival', 7, 0.5 * T, T) == (7, 0.5 * T)
    assert effect_instant('arrival', 7, 1.2 * T, T) == (8, 0.0)  # after the period: next start
    assert effect_instant('arrival', 7, -1e-5, T) == (7, 0.0)
    assert effect_instant('next_period', 7, 0.1 * T, T) == (8, 0.0)
    assert effect_instant('sample', 7, 0.9 * T, T) == (7, 0.0)
    s = CommandSchedule(T)
    a, b = np.array([1.0]), np.array([2.0])
    s.add(3, 0.25 * T, a)
    s.add(3, 0.75 * T, b)
    pieces, _ = s.take(3)
    assert [(p.start / T, p.length / T, None if p.u is None else p.u[0]) for p in pieces] == \
        [(0.0, 0.25, None), (0.25, 0.5, 1.0), (0.75, 0.25, 2.0)]
    assert s.take(4)[0] == (Piece(0.0, T, b),)


def test_delay_histogram_median_p99_and_missed_steps():
    st = DelayStats(T, delay=1)
    st.record([T + 0.4e-3] * 98 + [T + 1.5e-3, T + 1.9e-3])
    for on_time in [True] * 9 + [False]:
        st.step(on_time)
    f = st.figures()
    assert f.commands == 100 and f.steps == 10 and f.missed == 1
    assert abs(f.median - 2.4e-3) < T / 1000 and abs(f.p99 - 3.5e-3) < T / 1000
    snap = st.snapshot()
    st.record([T])
    st.step(False)
    w = st.figures(since=snap)
    assert (w.commands, w.steps, w.missed, w.median) == (1, 1, 1, T)


# ---------------------------------------------------------------------- lockstep
@pytest.mark.parametrize('delay', [0, 1, 2])
def test_lockstep_delay_holds_the_answer_to_state_k_minus_d(ros, probe, delay):
    ctl = FakeController(probe)
    probe.start()
    duration, N = 0.2, 100
    params = {**PLANT, 'effort_limits': [1.1, 1.0]}  # joint 1's answers saturate after 0.1 s
    sim = ros.start(SIM, '--ros-args', *ros_params({'lockstep': True, 'duration': duration,
                                                     'command_delay': delay, **params}))
    rc, out = finish(ros, sim, timeout=60.0)
    print(out)
    assert rc == 0 and 'Traceback' not in out
    js = by_stamp(ctl.states)
    assert sorted(js) == [k * T_NS for k in range(N + 1)], 'every state 0..N, once each'
    assert all(ctl.sent[k * T_NS] is not None for k in range(N + 1)), 'every state answered'
    # the reference: the commands shifted by d, brakes (state held, effort 0) before
    setup = build_plant(params)
    model, data = setup.model, setup.model.create_data()
    q, dq, effort = setup.q0.copy(), setup.dq0.copy(), np.zeros(model.n)
    for k in range(N + 1):
        m = js[k * T_NS]
        # bit for bit: arm_sim runs the same plant step on the same floats (the states and
        # answers cross DDS as IEEE doubles)
        np.testing.assert_array_equal(m.position, q, err_msg=f'q at state {k}')
        np.testing.assert_array_equal(m.velocity, dq, err_msg=f'dq at state {k}')
        np.testing.assert_array_equal(m.effort, effort, err_msg=f'effort at state {k}')
        if k == N:
            break
        if k < delay:
            effort = np.zeros(model.n)
            continue
        u = np.clip(answer((k - delay) * T_NS), -setup.effort_limits, setup.effort_limits)
        q, dq = integrate.step(model, data, q, dq, u, k * T, T, setup.disturbance, SUBSTEPS)
        effort = u
    assert np.any(np.abs(q - setup.q0) > 1e-3), 'the arm moved'
    s = delay_summary(out)
    assert (s['timing'], s['delay'], s['commands'], s['missed'], s['steps']) == \
        ('lockstep', delay, N - delay, 0, N)
    assert abs(s['median'] - delay * T) < 1e-9 and abs(s['p99'] - delay * T) < 1e-9


# ---------------------------------------------------------------------- real time
class Run:
    """A real-time run of arm_sim against the FakeController, and what it reported."""

    def __init__(self, ros, probe, tmp_path, timing: str, delay: int = 0,
                 skip_every: int = 0, answers: int = 1000):
        self.timing, self.delay = timing, delay
        self.ctl = FakeController(probe, skip_every)
        self.diags = probe.collect(DiagnosticArray, '/diagnostics')
        probe.start()
        path = tmp_path / 'timing.npz'
        self.params = dict(PLANT)
        # command_timeout out of the way: a starved test process must not turn this into a
        # timeout run (zero torque instead of the commands the record says)
        sim = ros.start(SIM, '--ros-args', *ros_params(
            {'lockstep': False, 'duration': 0.0, 'command_delay': delay,
             'command_timing': timing, 'command_timeout': 1000000, **self.params}),
            env={**ros.env, 'TVSL_TIMING_FILE': str(path)})
        # `answers` states answered (2 s at T = 2 ms), however long discovery took, and a
        # diagnostics report after the first answer
        try:
            wait_until(lambda: len(self.ctl.by_answer) >= answers, 60.0, 'the answers')
            n = len(self.diags)
            wait_until(lambda: len(self.diags) > n, 10.0, 'a diagnostics report')
        finally:
            self.out = ros.stop(sim, signal.SIGTERM)
        print(self.out)
        # the states arm_sim published reached this process's reader; a busy spin thread may
        # still be taking them
        seen = -1
        while seen != len(self.ctl.states):
            seen = len(self.ctl.states)
            time.sleep(0.5)
        assert sim.returncode == 0 and 'Traceback' not in self.out
        self.summary = delay_summary(self.out)
        rec = np.load(path)
        self.P = rec['state_published_ns'] * 1e-9  # instant state k went out [s, steady]
        self.N = len(self.P) - 1  # steps integrated
        assert int(re.search(r'stopped: (\d+) steps', self.out).group(1)) == self.N
        self.arrival = rec['command_arrival_ns'] * 1e-9
        self.step = rec['command_effect_step']
        self.offset = rec['command_effect_offset']
        self.data = rec['command_data']
        assert str(rec['command_timing']) == timing and int(rec['command_delay']) == delay
        # arm_sim keeps the newest command only (depth 1): a starved executor takes fewer
        print(f'arm_sim took {len(self.arrival)} of {len(self.ctl.by_answer)} answers')
        assert len(self.arrival) > 100, 'the controller answered'
        self.js = by_stamp(self.ctl.states)
        print(f'the probe heard {len(self.js)} of {self.N + 1} states')
        # (the domain is pid-based: a parallel run on it mixes its states and commands in)
        assert max(self.js) <= self.N * T_NS, 'states of another arm_sim on this DDS domain'
        # the newest state published before each arrival: what it is taken to answer
        self.answered = np.searchsorted(self.P, self.arrival, side='right') - 1
        setup = build_plant(self.params)
        self.setup, self.model = setup, setup.model
        self.mdata = setup.model.create_data()

    # -------------------------------------------------------------- from the record
    def pieces(self):
        """Per step k < N: [(start, length, u or None)] from the reported effects."""
        by_step = defaultdict(list)
        for i in np.flatnonzero(self.step >= 0):
            by_step[int(self.step[i])].append((float(self.offset[i]), self.data[i]))
        held, out = None, []
        for k in range(self.N):
            start, u, pcs = 0.0, held, []
            for tau, v in sorted(by_step.get(k, []), key=lambda e: e[0]):
                if tau > start:
                    pcs.append((start, tau - start, u))
                    start = tau
                u = v
            pcs.append((start, T - start, u))
            held = u
            out.append(pcs)
        return out

    def check_states(self, pieces) -> int:
        """Every heard state k+1 is state k integrated over its pieces with the plant step
        (old torque until the instant a command took effect, new after; brakes: the state
        held); every effort their time-weighted mean. The number of steps checked."""
        dist = self.setup.disturbance
        checked = 0
        for k in range(self.N):
            a, b = self.js.get(k * T_NS), self.js.get((k + 1) * T_NS)
            if a is None or b is None:
                continue
            q, dq = np.array(a.position), np.array(a.velocity)
            mean = np.zeros(self.model.n)
            for start, length, u in pieces[k]:
                if u is None or length <= 0.0:
                    continue
                sub = SUBSTEPS if length == T else max(1, math.ceil(SUBSTEPS * length / T
                                                                    - 1e-9))
                q, dq = integrate.step(self.model, self.mdata, q, dq, u, k * T + start, length,
                                       dist, sub)
                mean += u * (length / T)
            np.testing.assert_array_equal(b.position, q, err_msg=f'q at state {k + 1}')
            np.testing.assert_array_equal(b.velocity, dq, err_msg=f'dq at state {k + 1}')
            # a sum of at most a few products: rounding of the order of 1e-16 relative
            np.testing.assert_allclose(b.effort, mean, rtol=1e-12, atol=1e-15,
                                       err_msg=f'effort at state {k + 1}')
            checked += 1
        return checked

    def expected_figures(self):
        """Median and missed steps by the rule of the module docstrings, from the record."""
        applied = self.step >= 0
        applied &= self.step < self.N
        d = ((self.step - self.answered) * T + self.offset)[applied]
        med = np.sort(d)[math.ceil(0.5 * len(d)) - 1] if len(d) else math.nan
        first = int(self.answered[0])
        missed = 0
        for k in range(first, self.N - 1):  # step N-1 is not counted (module docstring)
            hit = (self.arrival >= self.P[k]) & (self.arrival < min(self.P[k] + T,
                                                                     self.P[k + 1]))
            missed += not hit.any()
        return med, missed, self.N - 1 - first

    def check_figures(self):
        med, missed, steps = self.expected_figures()
        s = self.summary
        applied = (self.step >= 0) & (self.step < self.N)
        true = [(self.step[i] - self.ctl.by_answer[tuple(self.data[i])] // T_NS) * T
                + self.offset[i] for i in np.flatnonzero(applied)]
        print(f'delay by the stamps answered (what arm_sim cannot see): median '
              f'{np.median(true) * 1e3:.3f} ms, p99 {np.percentile(true, 99) * 1e3:.3f} ms')
        print(f'{self.timing}, command_delay {self.delay}: {s}; from the record: median '
              f'{med * 1e3:.3f} ms, {missed} of {steps} steps missed')
        assert (s['timing'], s['delay']) == (self.timing, self.delay)
        assert (s['missed'], s['steps']) == (missed, steps)
        assert abs(s['median'] - med) <= DELAY_RESOLUTION
        return med

    def delays(self) -> np.ndarray:
        """The measured delay [s] of every command that took effect (the record's rule)."""
        applied = (self.step >= 0) & (self.step < self.N)
        return ((self.step - self.answered) * T + self.offset)[applied]

    def statuses(self) -> list:
        out = []
        for _, msg in list(self.diags):
            for st in msg.status:
                if st.name == 'arm_sim: command timing':
                    out.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))
        assert out, 'arm_sim published its command timing on /diagnostics'
        for level, message, values in out:
            assert values['command_timing'] == self.timing
            assert values['command_delay'] == str(self.delay)
            assert values['run: commands applied'].isdigit()
            # WARN exactly when a step missed its period since the previous report
            assert (level == DiagnosticStatus.WARN) == (int(values['missed steps']) > 0), \
                (level, message, values)
        return out

    def answer_of(self, effort) -> int | None:
        """The state [index] whose answer was held over a whole step, None for brakes."""
        e = tuple(effort)
        if e == (0.0, 0.0):
            return None
        assert e in self.ctl.by_answer, f'applied {e} is no answer of the controller'
        return self.ctl.by_answer[e] // T_NS


@pytest.mark.parametrize('delay,skip_every', [(0, 25), (1, 0)])
def test_real_time_next_period_holds_each_answer_from_the_next_period(ros, probe, tmp_path,
                                                                       delay, skip_every):
    run = Run(ros, probe, tmp_path, 'next_period', delay, skip_every)
    assert run.check_states(run.pieces()) >= MIN_CHECKED
    exact = later = 0
    started = False
    for k in range(run.N):
        b = run.js.get((k + 1) * T_NS)
        if b is None:
            continue
        j = run.answer_of(b.effort)
        if j is None:
            assert not started, f'brakes again at step {k}'
            continue
        started = True
        # held over [t_k, t_k+1]: the answer to state k - 1 - d at the latest, never to k
        assert j <= k - 1 - delay, (k, j)
        exact += j == k - 1 - delay
        later += j < k - 1 - delay
    print(f'{exact} steps held the answer to the state {1 + delay} periods before, {later} an '
          'older one')
    assert started and exact > 0
    med = run.check_figures()
    assert abs(med - (1 + delay) * T) < 1e-9, 'the measured delay is 1 + d periods'
    # 1 + d periods, 2 + d for a command that arrived while the next state was computed
    d = run.delays()
    assert np.all((np.abs(d - (1 + delay) * T) < 1e-12) | (np.abs(d - (2 + delay) * T) < 1e-12))
    assert run.summary['p99'] <= (2 + delay) * T + DELAY_RESOLUTION
    statuses = run.statuses()
    if skip_every:
        # the unanswered states missed their period, and /diagnostics said so
        assert run.summary['missed'] >= (run.N - 1) // skip_every // 2
        assert any(level == DiagnosticStatus.WARN and 'missed their period' in message
                   for level, message, _ in statuses)


def test_real_time_arrival_takes_effect_when_the_command_arrives(ros, probe, tmp_path):
    run = Run(ros, probe, tmp_path, 'arrival')
    applied = np.flatnonzero((run.step >= 0) & (run.step < run.N))
    mid = 0
    for i in applied:
        k, tau, a = int(run.step[i]), float(run.offset[i]), run.arrival[i]
        assert 0.0 <= tau < T
        if tau > 0.0:
            # in effect at its arrival on the wall clock: t_k <-> the instant state k went
            # out (the ns records: 1 us covers their rounding)
            assert abs(run.P[k] + tau - a) < 1e-6, (k, tau)
            mid += 1
        else:
            # from the start of step k: it arrived before state k went out (after step k-1
            # had been integrated, or more than T after state k-1)
            assert a <= run.P[k] + 1e-6, k
        # it is one of the controller's answers, to a state published before it arrived
        j = run.ctl.by_answer[tuple(run.data[i])] // T_NS
        assert j <= run.answered[i]
    print(f'{mid} of {len(applied)} commands took effect within a step')
    # each command above met the rule; what is asserted of the count is that the mid-step
    # case was exercised, not how fast this host answers: how many answers arrive within
    # their period is the Python fake's and the load's (measured 864 of 987 here, quiet)
    assert mid >= 10, 'no command took effect within its step: the mid-step rule went unchecked'
    assert run.check_states(run.pieces()) >= MIN_CHECKED
    # the first command: brakes until it arrived, then it: effort = u (T - tau) / T
    i = applied[0]
    k, tau = int(run.step[i]), float(run.offset[i])
    b = run.js.get((k + 1) * T_NS)
    if b is not None and not np.any(run.step[applied[1:2]] == k):
        np.testing.assert_allclose(b.effort, run.data[i] * (T - tau) / T, rtol=1e-12)
    run.check_figures()
    # in effect at most T after the newest state published before it arrived (T: it came
    # while the next state was computed)
    d = run.delays()
    assert np.all((d >= 0.0) & (d <= T + 1e-12)), d
    statuses = run.statuses()
    print(statuses[-1])


def test_real_time_sample_holds_the_newest_answer_over_the_whole_period(ros, probe, tmp_path):
    run = Run(ros, probe, tmp_path, 'sample')
    pieces = run.pieces()
    assert all(len(p) == 1 for p in pieces), 'a whole-step torque in every step'
    assert run.check_states(pieces) >= MIN_CHECKED
    own = 0
    for k in range(run.N):
        b = run.js.get((k + 1) * T_NS)
        j = None if b is None else run.answer_of(b.effort)
        if j is not None:
            assert j <= k, (k, j)  # held over [t_k, t_k+1]: the answer to k at best
            own += j == k
    print(f'{own} of {run.N} steps held the answer to their own state')
    assert own > 0
    run.check_figures()
    # held from the start of the period it arrived in: a delay of 0, or T when it arrived
    # while the next state was computed
    d = run.delays()
    assert np.all((np.abs(d) < 1e-12) | (np.abs(d - T) < 1e-12)), d
    run.statuses()


# ---------------------------------------------------------------------- refused values
def test_refused_command_delay_and_timing_at_start_up_name_the_rule(ros):
    cases = (('command_delay:=-1', 'command_delay = -1 must be in [0, 10000]'),
             ('command_timing:=bogus',
              "command_timing = 'bogus' must be one of: arrival, next_period, sample"))
    procs = [(ros.start(SIM, '--ros-args', '-p', arg), text) for arg, text in cases]
    for proc, text in procs:
        # a few s on a quiet machine; the cap is for a loaded one (exit is what is waited for)
        rc, out = finish(ros, proc, timeout=90.0)
        print(out)
        assert rc == 2 and 'Traceback' not in out, out
        assert len([ln for ln in out.splitlines() if text in ln]) == 1, out


def test_command_delay_and_timing_are_read_only_at_run_time(ros, probe):
    params = Params(probe, 'arm_sim')
    probe.start()
    sim = ros.start(SIM, '--ros-args', '-p', 'lockstep:=true', '-p', 'command_delay:=2',
                    '-p', 'command_timing:=next_period', '-p', 'wait_for_subscribers:=5')
    assert params.client.wait_for_services(timeout_sec=20.0)
    for name, value, before in (('command_delay', 1, 2), ('command_delay', -1, 2),
                                ('command_timing', 'bogus', 'next_period')):
        r = params.set(name, value)
        assert not r.successful and 'read-only' in r.reason, (name, r.reason)
        assert params.value(name) == before
    descs = params.describe(['command_delay', 'command_timing'])
    assert descs[0].integer_range[0].from_value == 0
    assert 'periods' in descs[0].description
    assert 'one of: arrival, next_period, sample' in descs[1].description
    out = ros.stop(sim)
    assert sim.returncode == 0, out
    wait_until(lambda: sim.poll() is not None, 5.0, 'arm_sim to exit')
