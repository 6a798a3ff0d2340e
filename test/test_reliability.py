"""Faults injected into the running processes: bad input, stale streams, limits, divergence,
restarts, kills, corrupt bags, load, and what listens on the network (README, RELIABILITY).

Every process runs through the `ros` fixture (loopback, a DDS domain of its own). The test
process is a participant too (`Probe` of test_nodes): it plays a fake plant, kills and restarts
nodes by pid, and reads /diagnostics.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
from mcap_ros2.decoder import DecoderFactory
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosbags.rosbag2 import Reader as RosbagsReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.bag.from_run import write_run_bag
from tvsl_control.bag.reader import read_bag
from tvsl_control.cli.itae_report import PLOT_FILES
from tvsl_control.core.design import tvsl_lines as design
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.params.tables import build_law
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO, kill_while_idle
from test_nodes import (PAPER000, PAPER001, Params, Probe, by_stamp, finish, joint_state,
                        publish_until_answered, stamp_ns, wait_until)

T = 0.002
SIM = 'tvsl_control.nodes.arm_sim'
CTL = 'tvsl_control.nodes.smc_controller'
REC = 'tvsl_control.nodes.mcap_recorder'
PLAY = 'tvsl_control.nodes.bag_play'
MS = 1_000_000


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


def diag_values(msg) -> dict:
    (st,) = [s for s in msg.status if s.name == 'smc_controller: control loop']
    return {'level': st.level, 'message': st.message,
            **{kv.key: kv.value for kv in st.values}}


def newest_diag(diags) -> dict:
    return diag_values(diags[-1][1])


# ---------------------------------------------------------------------- bad input, stale states
def test_controller_drops_bad_states_reports_saturation_and_stops_on_stale_states(ros, probe):
    """A fake plant feeds the controller; bad states in between are dropped and counted, the
    torque never leaves the controller's effort_limits, a stale stream gives one zero command,
    the motion resumes when states return, and a restarted plant (stamps from 0 again after a
    stale stream) starts a new motion there."""
    sc = load_scenario(PAPER000)
    commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    pub = probe.node.create_publisher(JointState, 'joint_states', QoSProfile(depth=10))
    params = Params(probe, 'smc_controller')
    probe.start()
    limit = 5.0  # N m: gravity alone needs more on joint 1, so it saturates
    # stop_action zero: this test is about the zero command (the hold torque: test_lifecycle).
    # A reader deeper than the default 1 (qos_overrides, as a user sets it): the bad states come
    # 30 ms apart, and a depth-1 reader lets the next replace one the controller has not taken
    # yet when it is stalled that long (a 0.3 s stop: 2 of 3 non-finite ones counted); each is
    # then taken, so the counts below hold on a loaded host
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'use_sim_time:=false',
                    '-p', 'state_timeout:=1000000', '-p', f'effort_limits:=[{limit}]',
                    '-p', 'stop_action:=zero',
                    '-p', 'qos_overrides./joint_states.subscription.depth:=20')
    names = ('joint1', 'joint2')

    spurious = []

    def ask(msg, want=None):
        """The controller's answer to `msg`. With a 50 ms state_timeout this process (the fake
        plant) can pause longer than that on a loaded machine: the controller then publishes
        its zero command, which is not the answer (`want`, the law's, is not zero); the
        answer to the state follows it."""
        n = publish_until_answered(pub, commands, msg)
        u = np.array(commands[n][1].data)
        if want is not None and not u.any() and np.any(want):
            spurious.append(stamp_ns(msg))
            wait_until(lambda: len(commands) > n + 1, 5.0, 'the answer after a zero command')
            u = np.array(commands[n + 1][1].data)
        return u

    def no_answer(msg):
        n = len(commands)
        pub.publish(msg)
        time.sleep(0.03)
        assert len(commands) == n, f'a bad state was answered: {msg}'

    values = {**sc.controller, 'effort_limits': [limit]}
    law = build_law(values)
    q = np.array(sc.plant['initial_positions'])
    dq = np.zeros(2)
    law.start(0.0, q, dq)
    rng = np.random.default_rng(7)
    saturated = np.zeros(2, dtype=int)
    for k in range(12):
        ns = k * 2 * MS
        if k % 2:  # joint_state_broadcaster style: every joint of the robot, in its own order
            msg = joint_state(ns, ('gripper', 'joint2', 'joint1'), [0.01, q[1], q[0]],
                              [0.0, dq[1], dq[0]])
        else:
            msg = joint_state(ns, names, q, dq)
        u = ask(msg)
        want = law.step(ns * 1e-9, q, dq)
        saturated += want.saturated
        np.testing.assert_allclose(u, want.u, rtol=1e-12, atol=1e-12)
        assert np.all(np.abs(u) <= limit), u
        if k == 5:
            nxt = ns + 1
            bad = [
                joint_state(nxt, names, [math.nan, 0.0], dq),
                joint_state(nxt, names, q, [math.inf, 0.0]),
                joint_state(nxt, names, [-math.inf, q[1]], dq),
                joint_state(nxt, ('joint1',), q[:1], dq[:1]),            # joint2 missing
                joint_state(nxt, ('joint1', 'joint1'), q, dq),           # duplicate names
                joint_state(ns - 2 * MS, names, q, dq),                  # stamp backwards
            ]
            short = joint_state(nxt, names, q, dq)
            short.position = [q[0]]
            long_ = joint_state(nxt, names, q, dq)
            long_.velocity = [0.0, 0.0, 0.0]
            for msg in bad + [short, long_]:
                no_answer(msg)
        q = q + T * dq
        dq = dq + rng.normal(0.0, 0.05, 2)
    assert all(math.isfinite(x) for _, m in commands for x in m.data)

    # stale: no state for more than state_timeout (now 25 periods = 0.05 s) -> one zero command
    n = len(commands)
    assert params.client.wait_for_services(timeout_sec=10.0)
    r = params.set('state_timeout', 25)
    assert r.successful, r.reason
    wait_until(lambda: len(commands) > n, 5.0, 'the zero command after state_timeout')
    assert list(commands[-1][1].data) == [0.0, 0.0]
    wait_until(lambda: diags and newest_diag(diags)['level'] == DiagnosticStatus.ERROR, 5.0,
               'diagnostics ERROR while stale')
    stale = newest_diag(diags)
    assert 'no joint_states' in stale['message'] and stale['state timeouts'] == '1'
    time.sleep(0.2)
    assert len(commands) == n + 1, 'one zero command, then silence'

    # the states come back (a later stamp): the running motion resumes, its time the stamps
    for k in range(40, 43):
        ns = k * 2 * MS
        want = law.step(ns * 1e-9, q, dq)
        u = ask(joint_state(ns, names, q, dq), want.u)
        saturated += want.saturated
        np.testing.assert_allclose(u, want.u, rtol=1e-12, atol=1e-12)
    # stale again, then the plant comes back restarted, its stamps from 0 again: that is a new
    # motion from there (a stamp older than the last answered one is dropped otherwise)
    n = len(commands)
    wait_until(lambda: len(commands) > n, 5.0, 'the second zero command')
    assert list(commands[-1][1].data) == [0.0, 0.0]
    time.sleep(0.1)
    q2, dq2 = q + 0.1, np.zeros(2)
    fresh = build_law(values, q_start=q2)
    fresh.start(0.0, q2, dq2)
    n_diag = len(diags)
    k = 0
    while k < 3 or len(diags) < n_diag + 2:  # states flow until two reports came (>= 1 s)
        want = fresh.step(k * T, q2, dq2)
        u = ask(joint_state(k * 2 * MS, names, q2, dq2), want.u)
        saturated += want.saturated
        np.testing.assert_allclose(u, want.u, rtol=1e-12, atol=1e-12)
        k += 1
        time.sleep(0.002)
        assert k < 5000, 'no diagnostics'
    answered = 15 + k
    r = params.set('state_timeout', 1000000)  # no further timeout before the summary
    assert r.successful, r.reason
    # a report made after the last answer (the reports come every second): its counts are the
    # run's whole, so they are held exactly
    n_diag = len(diags)
    wait_until(lambda: len(diags) > n_diag, 5.0, 'a report after the last answer')
    d = newest_diag(diags)
    print(f'diagnostics after {answered} answers:', d, f'zero commands skipped: {spurious}')
    assert d['level'] != DiagnosticStatus.ERROR and d['motions started'] == '2'
    assert int(d['answered']) == answered, (d['answered'], answered)
    # the two timeouts made above; this process, the fake plant, pausing longer than the 50 ms
    # state_timeout on a loaded machine adds one (the answers above still matched the law)
    assert int(d['state timeouts']) >= 2
    # each bad state above was sent once: counted once each under its rule
    for why, count in (('non-finite position or velocity', 3), ('missing joints', 1),
                       ('duplicate joint names', 1), ('array lengths differ from name', 2),
                       ('stamp older than the last answered one', 1)):
        assert int(d[f'dropped: {why}']) == count, (why, d)
    assert int(d['saturated steps: joint1']) == saturated[0], d  # the README's diagnostics key
    out = ros.stop(ctl)
    print(out)
    assert ctl.returncode == 0 and 'Traceback' not in out
    assert out.count('no joint_states for 0.05 s: published zero torque') >= 2  # see above
    assert out.count('joint_states restarted at stamp 0.000000 s (the last answered one was '
                     '0.084000 s): a new motion starts from this state') == 1, out
    assert out.count('motion start at stamp') == 2
    assert 'torque saturated at effort_limits on joint1' in out
    m = re.search(r'answered (\d+) states.* (\d) state timeouts, (\d) motions, saturated steps '
                  r'joint1: (\d+), joint2: (\d+)', out)
    assert m and int(m.group(1)) == answered and m.group(3) == '2', out
    # every zero command ask() skipped came from a state timeout the controller counted (one
    # zero per timeout), beyond the two this test forced: not any all-zero answer
    assert int(m.group(2)) >= 2 + len(spurious), (m.group(0), spurious)
    assert m.group(2) == d['state timeouts'], (m.group(0), d)  # none after that last report
    assert [int(m.group(i)) for i in (4, 5)] == saturated.tolist(), (m.group(0), saturated)


# ---------------------------------------------------------------------- divergence
def test_nonfinite_plant_state_stops_the_sim_with_a_message(ros, probe):
    states = probe.collect(JointState, 'joint_states')
    pub = probe.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                      QoSProfile(depth=10))
    probe.start()
    sim = ros.start(SIM, '--ros-args', '-p', 'lockstep:=true')
    wait_until(lambda: states, 30.0, 'state 0')
    wait_until(lambda: pub.get_subscription_count() > 0, 10.0, 'arm_sim to subscribe')
    for _ in range(5):
        n = len(states)
        pub.publish(Float64MultiArray(data=[1.0, -1.0]))
        wait_until(lambda: len(states) > n, 5.0, 'a step')
    pub.publish(Float64MultiArray(data=[1e300, 0.0]))  # finite, but the state overflows
    rc, out = finish(ros, sim, timeout=10.0)
    print(out)
    assert rc == 1 and 'Traceback' not in out
    lines = [ln for ln in out.splitlines() if 'simulation diverged, stopping' in ln]
    assert len(lines) == 1 and 'non-finite state at t = 0.012000 s' in lines[0], out
    # it names the joint (issue 25): joint1 took the 1e300 N m
    assert 'non-finite state at t = 0.012000 s: joint1 q = ' in lines[0], out
    js = by_stamp(states)
    assert sorted(js) == [k * 2 * MS for k in range(6)], 'the bad state is not published'
    assert all(math.isfinite(x) for m in js.values() for x in (*m.position, *m.velocity))


# ---------------------------------------------------------------------- parameters
def test_parameter_refusals_name_the_rule(ros, probe, tmp_path):
    params = Params(probe, 'smc_controller')
    sim_params = Params(probe, '/plant/arm_sim')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER001, '-p', 'dsmc.band_max:=[0.05]')
    sim = ros.start(SIM, '--ros-args', '-r', '__ns:=/plant', '-p', 'model:=scara_3dof',
                    '-p', 'lockstep:=true', '-p', 'wait_for_subscribers:=5')
    # start-up files that cannot run: one line naming the problem, exit 2, no traceback
    doc = yaml.safe_load(open(PAPER001))
    cases = []
    for name, edit, text in (
            ('type', lambda d: d['arm_sim']['ros__parameters'].update(sample_time='fast'),
             "parameter error: sample_time: expected double, got string 'fast'"),
            ('length', lambda d: d['arm_sim']['ros__parameters'].update(
                initial_positions=[0.1, 0.2]),
             'initial_positions has 2 values, expected 1 or one per joint (3)'),
            ('band', lambda d: d['smc_controller']['ros__parameters']['dsmc'].update(
                band_max=[0.01]), 'is not below T_max'),
            ('law', lambda d: d['smc_controller']['ros__parameters'].update(law='pid'),
             "law = 'pid' must be one of")):
        d = yaml.safe_load(yaml.safe_dump(doc))
        edit(d)
        path = tmp_path / f'{name}.yaml'
        path.write_text(yaml.safe_dump(d))
        mod = SIM if name in ('type', 'length') else CTL
        cases.append((name, mod, path, text))
    broken = tmp_path / 'broken.yaml'
    broken.write_text(open(PAPER001).read().replace('lockstep: true', 'lockstep: [true'))
    cases.append(('yaml', SIM, broken, 'parameter error'))
    # README: rcl logs its own line for broken YAML before ours
    rcl_says = {'yaml': 'Failed to parse global arguments'}

    assert params.client.wait_for_services(timeout_sec=20.0)
    assert sim_params.client.wait_for_services(timeout_sec=20.0)
    # every parameter of both nodes has a descriptor with its type and a description
    for client, node in ((params, 'smc_controller'), (sim_params, 'arm_sim')):
        names = client.names()
        ours = [n for n in names if n != 'use_sim_time' and not n.startswith('qos_overrides')
                and n != 'start_type_description_service']
        descs = client.describe(ours)
        assert len(ours) > 10
        for n, desc in zip(ours, descs):
            assert desc.type != 0 and desc.description, (node, n)
        ro = {n for n, desc in zip(ours, descs) if desc.read_only}
        assert {'model', 'sample_time'} <= ro, (node, ro)
        if node == 'smc_controller':
            assert {'joints', 'law'} <= ro
    refused = [
        # a gain change that pushes T_max of eq. (34) below T (band_max is set)
        (params, 'dsmc.delta_a', [40.0, 40.0, 40.0], r'sample_time = 0\.002 s is not below '
                                                     r'T_max = 0\.00123\d* s of eq\. \(34\)'),
        (params, 'dsmc.band_max', [0.01], r'not below T_max .* eq\. \(34\)'),
        (params, 'dsmc.h', [600.0], r'1 - h T'),
        (params, 'dsmc.lambda', [1.0, 2.0], r'dsmc\.lambda has 2 values, expected 1 or one per '
                                            r'joint \(3\)'),
        (params, 'joints', ['a', 'b', 'c'], r'read-only'),
        # rclpy's own rule for an integer range descriptor (the README: "out of range")
        (params, 'state_timeout', 0, r'^Parameter state_timeout out of range\. Min: 1, '
                                     r'Max: 1000000, value: 0$'),
        (sim_params, 'effort_limits', [1.0, 2.0], r'effort_limits has 2 values'),
        (sim_params, 'effort_limits', [-1.0], r'effort_limits.*> 0'),
        (sim_params, 'timeout_action', 'brake', r"timeout_action = 'brake' must be one of: "
                                                r"zero, hold"),
        (sim_params, 'model', 'planar_2dof', r'read-only'),
        (sim_params, 'command_timeout', 2.5, r"Wrong parameter type, expected 'Type.INTEGER'"),
    ]
    for client, name, value, reason in refused:
        before = client.value(name)
        r = client.set(name, value)
        assert not r.successful, (name, value)
        assert re.search(reason, r.reason), (name, r.reason)
        assert client.value(name) == before, name
    # accepted: integers for doubles, a gain change that keeps T < T_max
    r = params.set('dsmc.delta_a', [20, 20, 20], Parameter.Type.INTEGER_ARRAY)
    assert r.successful, r.reason
    assert params.value('dsmc.delta_a') == [20.0, 20.0, 20.0]
    r = sim_params.set('effort_limits', 50, Parameter.Type.INTEGER)
    assert r.successful, r.reason
    assert sim_params.value('effort_limits') == [50.0]
    r = sim_params.set('timeout_action', 'hold')
    assert r.successful, r.reason

    for proc in (ctl, sim):
        out = ros.stop(proc)
        assert proc.returncode == 0 and 'Traceback' not in out, out
    procs = [(name, ros.start(mod, '--ros-args', '--params-file', str(path)), text)
             for name, mod, path, text in cases]
    for name, proc, text in procs:
        # generous: the cases start at once, and on a loaded 2-core machine (load 17 seen)
        # their imports alone took longer than 30 s
        rc, out = finish(ros, proc, timeout=180.0)
        print(name, out)
        assert rc == 2, (name, out)
        assert 'Traceback' not in out, name
        lines = [ln for ln in out.splitlines() if text in ln]
        assert len(lines) == 1, (name, out)
        if name in rcl_says:
            assert rcl_says[name] in out, (name, out)


# ---------------------------------------------------------------------- restarts (real time)
def test_a_stall_of_arm_sim_is_not_a_silent_controller(ros, probe):
    """Real time: arm_sim itself stopped (SIGSTOP) for 0.6 s, 3 times its command_timeout of
    100 periods (0.2 s: a controller starved that long by a loaded machine is unlikely). No
    state went out meanwhile, so nothing was left unanswered: when it goes on, the
    controller's commands are applied, not timeout_action's zero torque."""
    states = probe.collect(JointState, 'joint_states')
    probe.start()
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                    '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                    '-p', 'command_timeout:=100')
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'use_sim_time:=false')
    wait_until(lambda: any(m.effort[0] for _, m in states[-50:]), 30.0, 'the first answer')
    t0 = next(stamp_ns(m) for _, m in list(states) if m.effort[0])
    wait_until(lambda: stamp_ns(states[-1][1]) > t0 + 200 * MS, 10.0, '0.2 s of motion')
    os.kill(sim.pid, signal.SIGSTOP)
    time.sleep(0.6)
    os.kill(sim.pid, signal.SIGCONT)
    k_cont = stamp_ns(states[-1][1])
    wait_until(lambda: stamp_ns(states[-1][1]) > k_cont + 500 * MS, 10.0, '0.5 s more')
    out = ros.stop(sim, signal.SIGTERM)    # first: then the controller is never missed
    ctl_out = ros.stop(ctl)
    print(out, ctl_out, sep='\n')
    assert sim.returncode == 0, out
    worst = float(re.search(r'worst ([\d.]+) ms', out).group(1))
    assert worst > 500.0, 'arm_sim was stopped for 0.6 s'
    assert 'no command for' not in out, out
    # and the last 0.1 s of torques are the controller's (law (5) never answers exactly 0; the
    # first states after the stall may carry the zero the controller's own state_timeout sent)
    after = [m.effort for s, m in by_stamp(states).items() if s > k_cont + 200 * MS]
    assert len(after) >= 50 and all(e[0] != 0.0 and e[1] != 0.0 for e in after[-50:])


def test_killed_controller_leaves_the_arm_held_and_a_new_one_picks_up(ros, probe):
    """Real time: SIGKILL the controller mid-motion. arm_sim's command_timeout applies
    timeout_action 'hold' (gravity compensated, velocity damped): the arm comes to rest where it
    is instead of falling. A new controller starts a new motion from that state and reaches the
    target."""
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    probe.start()
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                    '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                    '-p', 'command_timeout:=25', '-p', 'timeout_action:=hold',
                    # today's ideal timing: the discrete TVSL as built does not take a delay
                    '-p', 'command_timing:=sample')
    # state_timeout 5 s: kill_while_idle stops arm_sim until the controller is idle, and the
    # default 25 periods would have the controller notice that stall and publish its stop
    # command (a goodbye) before the SIGKILL
    ctl_args = ('--ros-args', '--params-file', PAPER000, '-p', 'use_sim_time:=false',
                '-p', 'law:=tvsl_discrete', '-p', 'state_timeout:=2500')
    wait_until(lambda: states, 30.0, 'joint_states')
    ctl = ros.start(CTL, *ctl_args)
    # the motion starts with the first command: the first state with a non-zero effort (the
    # probe may hear the controller's own topics only a moment later)
    wait_until(lambda: any(m.effort[0] for _, m in states[-50:]), 30.0, 'the first answer')
    t0 = next(stamp_ns(m) for _, m in list(states) if m.effort[0])
    # generous: 0.8 s of real-time motion took more than 10 s of waiting at load 17
    wait_until(lambda: stamp_ns(states[-1][1]) > t0 + 800 * MS, 60.0, '0.8 s of motion')
    kill_while_idle(ctl, sim)  # SIGKILL: no goodbye, no last command
    k_kill = stamp_ns(states[-1][1])
    dq_kill = np.abs(states[-1][1].velocity).max()
    # 1.2 s of simulated time held (not of wall time: a loaded machine slows the simulation)
    wait_until(lambda: stamp_ns(states[-1][1]) >= k_kill + 1200 * MS, 120.0, '1.2 s held')
    k_held = stamp_ns(states[-1][1])
    ctl2 = ros.start(CTL, *ctl_args)
    n_refs = len(refs)
    wait_until(lambda: len(refs) > n_refs + 10, 30.0, 'the new controller')
    restart = stamp_ns(refs[n_refs][1])
    wait_until(lambda: stamp_ns(states[-1][1]) > restart + 3000 * MS, 15.0, '3 s of motion')
    # the motion's end: a state the new controller answered (after its stop the arm integrates
    # its stop command, the hold torque G^(q) with neither damping nor disturbance rejection,
    # and drifts off the line: 0.06 rad on joint 2 within 0.1 s, which this test once measured)
    k_end = stamp_ns(refs[-1][1])
    out2 = ros.stop(ctl2)
    sim_out = ros.stop(sim, signal.SIGTERM)
    print(sim_out, out2, sep='\n')
    assert sim.returncode == 0 and ctl2.returncode == 0

    js = by_stamp(states)
    stamps = sorted(js)
    q = np.array([js[s].position for s in stamps])
    dq = np.array([js[s].velocity for s in stamps])
    u = np.array([js[s].effort for s in stamps])
    assert np.isfinite(q).all() and np.isfinite(dq).all() and np.isfinite(u).all()
    ts = np.array(stamps)
    hold = (ts > k_kill + 100 * MS) & (ts <= k_held)  # after the timeout, before the restart
    assert 'applying the hold torque' in sim_out
    late = (ts > k_kill + 600 * MS) & (ts <= k_held)
    drift = np.abs(q[hold] - q[ts <= k_kill][-1]).max()
    speed = np.abs(dq[late]).max()
    print(f'killed at {k_kill * 1e-9:.3f} s with |dq| = {dq_kill:.2f} rad/s; during the hold '
          f'the arm moved {drift:.3f} rad at most, |dq| <= {speed:.3f} rad/s after 0.6 s, '
          f'|u| <= {np.abs(u[hold]).max():.2f} N m')
    assert dq_kill > 1.0, 'killed mid-motion'
    # drift: the last command held for the timeout (25 states, one more for the kill between
    # two periods) at about the kill speed, then the critically damped hold (w = 20 rad/s)
    # stops a speed v0 within v0 / (w e); +0.02 rad for the disturbance. Measured 0.12-0.13
    # against a bound of ~0.16 at dq_kill = 1.97 rad/s.
    w = 20.0
    drift_bound = dq_kill * (26 * T + 1.0 / (w * math.e)) + 0.02
    assert drift < drift_bound, (drift, drift_bound)
    # the hold is the README's law from the arm's model, state by state: the torque held over
    # step k (reported with state k + 1) is C dq + G - D (2 w dq + w^2 (q - q_hold)) of state
    # k, q_hold the state at which the timeout began (the first step whose torque is not the
    # last command's, held for the 25 periods after the controller's last answer)
    arm = load_model('planar_2dof')
    after = [s for s in stamps if k_kill - 100 * MS < s <= k_held]

    def same(a, b):
        return a in js and b in js and np.array_equal(js[a].effort, js[b].effort)
    k_t = next(s for s in after if not same(s, s - 2 * MS)
               and all(same(s - 2 * MS * i, s - 2 * MS * (i + 1)) for i in range(1, 21))) - 2 * MS
    # (the probe may hear the last states late: k_kill is the newest it had heard at the kill)
    assert k_kill - 2 * MS <= k_t - 25 * 2 * MS <= k_kill + 200 * MS, (k_t, k_kill)
    q_hold = np.array(js[k_t].position)
    checked = 0
    for s in after:
        if s < k_t or s + 2 * MS not in js or s + 2 * MS > k_held:
            continue
        qs, dqs = np.array(js[s].position), np.array(js[s].velocity)
        want = arm.nonlinear(qs, dqs) - arm.inertia(qs) @ (2 * w * dqs + w * w * (qs - q_hold))
        np.testing.assert_allclose(js[s + 2 * MS].effort, want, rtol=1e-9, atol=1e-9)
        checked += 1
    print(f'hold law checked on {checked} of {(k_held - k_t) // (2 * MS)} steps')
    assert checked >= 100, checked  # of ~600: the steps the probe heard both ends of
    # late in the hold, d(t) (0.3 cos 10t, 0.4 cos 5t N m) alone moves the arm: on the hold's
    # linear loop (ddq = -2 w dq - w^2 e + D^-1 d), |dq_i| <= sum_j |D^-1(q_hold)_ij| A_j
    # om_j / |w^2 - om_j^2 + 2 i w om_j|, plus what is left of the braking 0.55 s after the
    # timeout began (v0 |1 - w t| exp(-w t), 4e-4 rad/s); 10 % for the sampled hold
    amp, om = np.array([0.3, 0.4]), np.array([10.0, 5.0])
    steady = np.abs(np.linalg.inv(arm.inertia(q_hold))) @ (amp * om / np.abs(w * w - om * om
                                                                               + 2j * w * om))
    print(f'|dq| late in the hold: {np.abs(dq[late]).max(axis=0)} rad/s, bound {steady}')
    assert np.all(np.abs(dq[late]).max(axis=0) <= 1.1 * steady + 4e-4), steady
    assert speed < 0.3   # the same bound over every position of the arm: 0.11 / 0.30 rad/s
    # the new controller: a new motion (t = 0) from the state it first saw, to the target
    m = re.search(r'motion start at stamp ([\d.]+) s: law tvsl_discrete, q = \[([^\]]+)\]', out2)
    assert m, out2
    start = int(round(float(m.group(1)) * 1e6)) * 1000
    assert start > k_held - 300 * MS
    np.testing.assert_allclose([float(x) for x in m.group(2).split(',')], js[start].position)
    # ... and its error follows the line designed for that e(0) (paper 000 eqs. 7-10)
    ctl_sc = load_scenario(PAPER000).controller
    target = np.array(ctl_sc['target_positions'])
    e0 = np.array(js[start].position) - target
    t_end = (k_end - start) * 1e-9
    lines = design.design_lines(e0, ctl_sc['tvsl.v_max'], ctl_sc['tvsl.a_max'], ctl_sc['tvsl.c_f'])
    e_line = np.array([design.error_on_line(t_end, d.A, d.e0, d.c_f)[0] for d in lines])
    e_end = np.array(js[k_end].position) - target
    print(f'new motion: e {e0} -> {e_end} rad after {t_end:.2f} s (on its line: {e_line})')
    # measured 2-4e-5 rad off the line after 3 s alone (five runs), 1.2e-4 beside a busy loop,
    # 1.1e-2 once inside a full make test: answers later than their period (a delay of 1 on
    # those steps, which the law declaring 0 does not expect) push it off and it comes back.
    # So the bound follows what this run measured: a step that held the previous answer
    # (command_timing 'sample': a late answer leaves the last one applied, the same effort
    # twice; fresh answers during a motion under d(t) never repeat a torque exactly)
    motion = [s for s in stamps if start < s <= k_end and s - 2 * MS in js]
    stale = sum(np.array_equal(js[s].effort, js[s - 2 * MS].effort) for s in motion)
    print(f'new motion: {stale} of {len(motion)} steps held a stale answer')
    np.testing.assert_allclose(e_end, e_line, atol=1e-4 if stale == 0 else 0.05)


# ---------------------------------------------------------------------- restarts (lockstep)
def test_lockstep_pipeline_survives_killed_recorder_and_controller(ros, probe, tmp_path):
    """Lockstep pipeline with a recorder. SIGKILL the recorder: its bag opens in rosbags, mcap's
    stream reader and ours, holding every state from 0 on up to at most the last flush period.
    SIGKILL the controller: arm_sim waits and re-sends; a new controller picks up the pending
    state, so the run loses no state."""
    bag = tmp_path / 'killed'
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    probe.start()
    rec = ros.start(REC, '--ros-args', '-p', f'output:={bag}')
    ctl_args = ('--ros-args', '--params-file', PAPER000)
    ctl = ros.start(CTL, *ctl_args)
    for topic in ('smc_controller/reference',):
        wait_until(lambda: probe.subs[topic].get_publisher_count() > 0, 30.0, 'controller')
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'duration:=8.0',
                    '-p', 'wait_for_subscribers:=3')
    wait_until(lambda: states and stamp_ns(states[-1][1]) > 3000 * MS, 60.0, '3 s simulated')
    kill_while_idle(rec, sim)
    killed_at = time.time()
    wait_until(lambda: stamp_ns(states[-1][1]) > 4500 * MS, 30.0, '4.5 s simulated')
    kill_while_idle(ctl, sim)
    # arm_sim re-sends its pending state every 0.2 s without a command: two copies of a stamp
    # mark where it waits (a fixed sleep raced a probe that was behind on a loaded machine);
    # then two more re-sends, 0.4 s, without a newer state
    n_kill = len(states)

    def resent(times):
        seen = [stamp_ns(m) for _, m in list(states)[n_kill - 1:]]
        return seen.count(max(seen)) >= times

    wait_until(lambda: resent(2), 30.0, 'arm_sim re-sending the pending state')
    k_kill = max(stamp_ns(m) for _, m in list(states)[n_kill - 1:])
    wait_until(lambda: resent(4), 30.0, 'two more re-sends')
    assert stamp_ns(states[-1][1]) == k_kill, 'lockstep: nothing integrated without a command'
    ctl2 = ros.start(CTL, *ctl_args)
    rc, sim_out = finish(ros, sim, timeout=60.0)
    out2 = ros.stop(ctl2)
    print(sim_out, out2, sep='\n')
    assert rc == 0, sim_out
    js = by_stamp(states)
    assert sorted(js) == [k * 2 * MS for k in range(4001)], 'every state 0..N, once each'
    assert all(math.isfinite(x) for m in js.values() for x in m.position)
    m = re.search(r'motion start at stamp ([\d.]+) s', out2)
    assert m and int(round(float(m.group(1)) * 1e6)) * 1000 == k_kill, (out2, k_kill)
    assert 're-sending it' in sim_out

    # the SIGKILLed recorder's bag, read by an independent reader: mcap's non-seeking reader,
    # decoding every message with mcap_ros2 from the schema text in the file, up to the cut;
    # and by ours. (rosbags and mcap's seeking reader need the summary at the end: rosbags
    # refuses the file, "File end magic is invalid".)
    counts = {}
    with open(bag / 'killed_0.mcap', 'rb') as handle:
        reader = NonSeekingReader(handle, decoder_factories=[DecoderFactory()])
        try:
            for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if channel.topic == '/joint_states':
                    assert list(decoded.name) == ['joint1', 'joint2']
        except (EndOfFile, struct.error):
            pass
    with pytest.raises(Exception, match='magic'):
        RosbagsReader(bag).open()
    with read_bag(bag) as ours:
        assert not ours.complete
        ojs = ours.joint_states('/joint_states')
        log_end = ojs.log_time_ns.max() * 1e-9
        stamps = np.sort(ojs.stamp_ns)
        our_total = sum(t.count for t in ours.topics.values())
    print(f'killed recorder: {counts} on disk; last message {killed_at - log_end:.2f} s '
          'before the kill')
    assert counts['/joint_states'] == len(stamps) > 200
    assert sum(counts.values()) == our_total
    np.testing.assert_array_equal(stamps, np.arange(len(stamps)) * 2 * MS)  # a prefix from 0
    # at most the last flush period (1 s) is lost, plus the lag of a starved writer thread: 0.06-
    # 0.81 s measured with two busy loops on the 2 cores, so 1 s of slack (a wall-clock bound:
    # the recorder stamps its log times on receipt)
    assert killed_at - log_end < 1.0 + 1.0, 'at most about the last flush period (1 s) is lost'


# ---------------------------------------------------------------------- bags
@pytest.fixture(scope='module')
def run_bag(tmp_path_factory):
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    path = tmp_path_factory.mktemp('rel') / 'run'
    write_run_bag(path, sc.simulate(duration=8.0), ['joint1', 'joint2'])
    return path


def _report(*args):
    return subprocess.run([sys.executable, '-m', 'tvsl_control.cli.itae_report',
                           *map(str, args)], capture_output=True, text=True, cwd=REPO)


def test_corrupt_truncated_and_empty_bags(ros, run_bag, tmp_path):
    mcap = run_bag / 'run_0.mcap'
    data = mcap.read_bytes()
    with read_bag(run_bag) as whole:
        total = sum(t.count for t in whole.topics.values())
    bags = {}
    # a byte flipped in the middle of the first chunk (CRC-covered), wherever that chunk lies:
    # a byte at a fixed fraction of the file may fall outside every chunk (seen: accepted)
    from mcap.reader import make_reader
    with open(mcap, 'rb') as handle:
        first = min(make_reader(handle).get_summary().chunk_indexes,
                    key=lambda c: c.chunk_start_offset)
    at = first.chunk_start_offset + first.chunk_length // 2
    for name, content in (('truncated', data[:int(len(data) * 0.7)]), ('empty', b''),
                          ('garbage', b'\x00not an mcap file' * 40),
                          ('flipped', data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1:]),
                          ('header_only', data[:8])):
        d = tmp_path / name
        d.mkdir()
        (d / f'{name}_0.mcap').write_bytes(content)
        bags[name] = d
    (tmp_path / 'no_mcap').mkdir()
    (tmp_path / 'no_mcap' / 'metadata.yaml').write_text((run_bag / 'metadata.yaml').read_text())
    bags['no_mcap'] = tmp_path / 'no_mcap'

    with read_bag(bags['truncated']) as cut:
        kept = sum(t.count for t in cut.topics.values())
        assert cut.truncated and 0 < kept < total
    # truncated by a crash: read up to the last complete chunk, by both tools
    rep = _report(bags['truncated'], '--json', '-')
    assert rep.returncode == 0, rep.stderr
    doc = json.loads(rep.stdout[rep.stdout.index('{'):])
    assert 0 < doc['duration'] < 8.0
    play = ros.start(PLAY, str(bags['truncated']), '--rate', '20', '--delay', '0')
    rc, out = finish(ros, play, timeout=60.0)
    assert rc == 0 and f'played {kept} messages' in out, out
    # corrupt, empty or missing: one line, non-zero, no traceback, the README's words
    said = {'empty': 'empty or truncated to nothing (0 bytes)',
            'header_only': 'empty or truncated to nothing (8 bytes)',
            'garbage': 'not an MCAP file (bad magic)',
            'flipped': rf'corrupt chunk at byte {first.chunk_start_offset} \(CRC mismatch\)',
            'no_mcap': 'no .mcap file in the bag directory'}
    procs = {name: ros.start(PLAY, str(d)) for name, d in bags.items() if name != 'truncated'}
    for name, d in bags.items():
        if name == 'truncated':
            continue
        rep = _report(d)
        assert rep.returncode == 2, (name, rep.stdout, rep.stderr)
        assert 'Traceback' not in rep.stderr and len(rep.stderr.strip().splitlines()) == 1, \
            (name, rep.stderr)
        rc, out = finish(ros, procs[name], timeout=30.0)
        lines = out.strip().splitlines()
        assert rc == 1 and len(lines) == 1 and lines[0].startswith('bag_play: error: '), \
            (name, out)
        print(f'{name}: itae_report: {rep.stderr.strip()} | bag_play: {lines[0]}')
        want = said[name] if name == 'flipped' else re.escape(said[name])
        assert re.search(want, rep.stderr) and re.search(want, lines[0]), (name, rep.stderr, lines)


# ---------------------------------------------------------------------- outputs
def test_no_output_is_overwritten_or_followed(ros, run_bag, tmp_path):
    out_json, plots = tmp_path / 'r.json', tmp_path / 'plots'
    first = _report(run_bag, '--json', out_json, '--plot', plots)
    assert first.returncode == 0, first.stderr
    assert sorted(p.name for p in plots.iterdir()) == sorted(PLOT_FILES)
    before = {p: p.stat().st_mtime_ns for p in [out_json, *plots.iterdir()]}
    for args in (('--json', out_json), ('--plot', plots)):
        again = _report(run_bag, *args)
        assert again.returncode == 2 and 'pass --overwrite' in again.stderr, again.stderr
        assert len(again.stderr.strip().splitlines()) == 1
    assert {p: p.stat().st_mtime_ns for p in before} == before, 'nothing was touched'
    assert _report(run_bag, '--json', out_json, '--plot', plots, '--overwrite').returncode == 0
    # a symlink planted at an output path is never followed, even with --overwrite
    outside = tmp_path / 'outside'
    outside.mkdir()
    link = tmp_path / 'link.json'
    link.symlink_to(outside / 'victim.json')
    refused = _report(run_bag, '--json', link)
    assert refused.returncode == 2 and not (outside / 'victim.json').exists()
    assert _report(run_bag, '--json', link, '--overwrite').returncode == 0
    assert not link.is_symlink() and link.is_file() and not (outside / 'victim.json').exists()
    # mcap_recorder refuses an existing bag
    rec = ros.start(REC, '--ros-args', '-p', f'output:={run_bag}')
    rc, out = finish(ros, rec, timeout=30.0)
    assert rc == 1 and 'already exists' in out and 'Traceback' not in out, out
    assert (run_bag / 'run_0.mcap').stat().st_size > 0


# ---------------------------------------------------------------------- load, sockets
# pytest.ini's 300 s would cut its own 900 s wait for the soak (240 s ran out at load 20)
@pytest.mark.timeout(900 + 60)
def test_pipeline_load_memory_stays_flat_and_only_dds_listens(ros, tmp_path, domain_id):
    """100 s simulated (50 000 steps, lockstep) through the three nodes with a recorder, a new
    target every 3 s, a busy loop competing for the CPU; tools.soak samples /proc
    every second and checks that the bag holds every message. RSS growth bound: 250 B per
    step of the window from the sample 15 s (wall) after arm_sim started to the end (the window
    must hold 8000 steps or more, so a run too fast for its warm-up fails instead of measuring
    over nothing: 100 s simulated leave ~20 000 steps at a real-time factor of 4, the fastest
    lockstep pipeline measured here -- 50 s left none on an idle host -- and ~41 000 at 1.2,
    a loaded one). The
    recorder's RSS climbs by ~3 MB over its
    first ~15 s (the chunk buffer grows to 768 KiB, DDS and allocator pools fill; with a
    warm-up of 10 s it once measured 4.2 MB under load) and then stays within +-0.6 MB for 10
    minutes (make soak, which holds the long-run claim); a leak of 250 bytes per step in any
    node exceeds the bound."""
    # the bound, the window and the warm-up as docs/reliability.md prints them
    row = (Path(__file__).resolve().parents[1] / 'docs' / 'reliability.md').read_text()
    m = re.search(r'RSS growth of every node from (\d+) s after start to the end < (\d+) B per '
                  r'step of that window.*?the window at least (\d+) steps', row)
    assert m, 'docs/reliability.md no longer prints the memory bound'
    warmup, per_step, min_window = (int(x) for x in m.groups())
    assert (warmup, per_step, min_window) == (15, 250, 8000)  # what the docstring explains
    report = tmp_path / 'soak.json'
    # a busy loop competes for the 2 cores: the recorder is starved now and then, and still
    # nothing may be lost (the publishers' history is the repair window)
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    try:
        proc = ros.start('tools.soak', '--duration', '100', '--retarget', '3',
                         '--warmup', str(warmup),
                         '--output', str(tmp_path / 'soak'), '--json', str(report))
        rc, out = finish(ros, proc, timeout=900.0)  # generous: 240 s ran out at load 20
    finally:
        hog.kill()
        hog.wait()
    print(out)
    assert rc == 0, out
    doc = json.loads(report.read_text())
    assert doc['problems'] == [] and doc['bag']['complete']
    assert doc['bag']['joint_states_stamps_ok']  # every state 0..50000 (a re-send twice)
    # one answer per state, and the stop command the controller published at its SIGINT
    assert doc['bag']['counts']['/effort_controller/commands'] == 50002
    assert doc['retargets'] >= 3
    for name, m in doc['memory'].items():
        assert m['samples'] >= 5, name
        # the steps the growth is measured over (arm_sim's rate taken as even over the run):
        # a run faster than its warm-up leaves none (memory_report then compares the end
        # sample with itself), so the bound is 250 B per step of the window, over a window long
        # enough for that to stand above the plateau's +-0.6 MB wander (8000 steps: 2 MB)
        window = doc['steps'] * (m['t_end'] - m['t_start']) / doc['wall_s']
        print(f'{name}: growth {m["growth_mb"]:.2f} MB over {window:.0f} steps')
        assert window >= min_window, (name, window, f'too fast a run for its {warmup} s warm-up')
        assert m['growth_mb'] < per_step * 1e-6 * window, (name, m, window)
        assert m['hwm_end_mb'] - m['hwm_start_mb'] < per_step * 1e-6 * window, (name, m, window)
    # sockets seen during the run: UDP only; the domain's RTPS ports among them
    rtps = range(7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1))
    for name, socks in doc['sockets'].items():
        assert socks, name
        assert all(s['proto'] in ('udp', 'udp6') for s in socks), (name, socks)
        assert any(s['port'] in rtps for s in socks), (name, socks)
        # the six of the README: four on 127.0.0.1, Fast DDS's send sockets on 0.0.0.0 and eth0
        on = [s['ip'] for s in socks]
        assert len(socks) == 6 and on.count('127.0.0.1') == 4 and on.count('0.0.0.0') == 1, socks
    assert doc['socket_violations'] == {'recorder': [], 'controller': [], 'sim': []}
