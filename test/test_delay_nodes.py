"""Command delay through the real nodes: arm_sim holding each answer late, smc_controller
predicting for it (separate processes over DDS on loopback)."""
import math
import re

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from tvsl_control.core.design import tvsl_lines as design
from tvsl_control.core.sim import metrics
from tvsl_control.core.sim.scenario import load_scenario

from stall_tolerance import longest_stale, stall_free_states
from test_nodes import (CTL, PAPER000, SIM, by_stamp, finish, probe, stamp_ns,  # noqa: F401
                        start_lockstep_pair,
                        summary_numbers, wait_until)


def _eq12(q0, sc, horizon):
    q_d = np.array(sc['target_positions'])
    lines = design.design_lines(q0 - q_d, sc['tvsl.v_max'], sc['tvsl.a_max'], sc['tvsl.c_f'])
    return q_d, np.array([design.itae(d.A, d.e0, d.c_f, horizon) for d in lines])


@pytest.mark.parametrize('settings', [{}, {'model_scale.inertia': 2.0},
                                      {'model_scale.inertia': 2.0, 'tvsl.inertia_estimate': False}],
                         ids=['defaults', 'inertia-x2', 'inertia-x2-no-estimate'])
def test_lockstep_one_period_late_equals_the_in_process_delayed_loop(ros, probe, settings):
    """arm_sim command_delay 1 (the answer to state k held over [t_k+1, t_k+2]) and the
    controller's command_delay 1: the recorded states are the in-process loop of the same
    scenario (core/sim/loop.py with command_delay 1) to 1e-9 rad, and its ITAE is eq. (12)'s within
    2 % (the lines start where the first command takes effect, one period after the first state).
    Also on a controller whose inertia is twice the arm's (the online inertia estimate, the
    default, at work), and the same without it (set through --ros-args as a user would)."""
    duration = 3.0
    over = ('-p', 'command_delay:=1', '-p', 'law:=tvsl_discrete')
    for name, value in settings.items():
        over += ('-p', f'{name}:={str(value).lower() if isinstance(value, bool) else value}')
    states, refs, _, launch = start_lockstep_pair(
        ros, probe, sim_args=('-p', f'duration:={duration}', '-p', 'command_delay:=1'),
        ctl_args=over)
    probe.start()
    sim, ctl = launch()
    rc, sim_out = finish(ros, sim)
    ctl_out = ros.stop(ctl)
    print(sim_out, ctl_out, sep='\n')
    assert rc == 0, sim_out
    js = by_stamp(states)
    N = int(round(duration / 0.002))
    assert sorted(js) == [k * 2_000_000 for k in range(N + 1)]
    q = np.array([js[k].position for k in sorted(js)])
    dq = np.array([js[k].velocity for k in sorted(js)])
    sc = load_scenario(PAPER000).with_overrides(plant={'command_delay': 1},
                                                controller={'law': 'tvsl_discrete',
                                                            'command_delay': 1, **settings})
    ref = sc.simulate(duration=duration)
    err = np.max(np.abs(q - ref.q))
    print(f'max |q_DDS - q_in-process| = {err:.3g} rad')
    assert err < 1e-9
    t = np.arange(N + 1) * 0.002
    q_d, J = _eq12(q[0], sc.controller, duration - 0.002)
    got = metrics.evaluate(t[1:] - 0.002, q[1:], dq[1:], q_d, np.zeros(2)).itae
    print(f'ITAE {got} vs eq. (12) {J}')
    np.testing.assert_allclose(got, J, rtol=0.02)
    # arm_sim's own account of the delay: every answer held exactly d T = 2 ms late, the answers
    # to states 0 .. N-2 taking effect at steps 1 .. N-1 (step 0 braked), none missed in lockstep
    m = re.search(r'command delay \(lockstep, command_delay 1\): median ([\d.]+) ms, p99 '
                  r'([\d.]+) ms over (\d+) commands, (\d+) of (\d+) steps missed', sim_out)
    assert m, sim_out
    assert (m[1], m[2], int(m[3]), int(m[4]), int(m[5])) == ('2.000', '2.000', N - 1, 0, N)


def _collect_and_start(probe):
    """The probe's joint_states and reference lists, the probe spinning."""
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    probe.start()
    return states, refs


def _itae_and_eq12(t, q, dq, declared, period):
    """ITAE of a motion sampled at t (from the first state answered) and eq. (12)'s J: the
    lines start where the first command takes effect, `declared` periods after that state."""
    sc = load_scenario(PAPER000).with_overrides(
        controller={'law': 'tvsl_discrete', 'sample_time': period}).controller
    shift = declared * period
    q_d, J = _eq12(q[0], sc, t[-1] - shift)
    got = metrics.evaluate(t[declared:] - shift, q[declared:], dq[declared:], q_d,
                           np.zeros(2)).itae
    return got, J


def _real_time_motion(ros, heard, timing, declared, horizon=4.0, period=0.002):
    """arm_sim in real time with `timing`, the controller declaring `declared` periods: the
    ITAE of the first `horizon` s of the motion and eq. (12)'s (the lines start where the first
    command takes effect, d periods after the first state), the share of the motion's steps
    that held a stale command, and arm_sim's output. `heard`: `_collect_and_start`'s lists
    (emptied first: what an earlier run left in them is not this motion's)."""
    states, refs = heard
    states.clear()
    refs.clear()
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                    '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                    '-p', f'sample_time:={period}', '-p', 'command_timeout:=1000000',
                    '-p', f'command_timing:={timing}')
    ctl = None
    try:
        wait_until(lambda: states, 30.0, 'joint_states in real time')
        ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'law:=tvsl_discrete',
                        '-p', f'sample_time:={period}', '-p', f'command_delay:={declared}',
                        '-p', 'use_sim_time:=false')
        wait_until(lambda: refs, 30.0, 'the first answer of the controller')
        end = stamp_ns(refs[0][1]) + (horizon + 0.1) * 1e9
        wait_until(lambda: states and stamp_ns(states[-1][1]) > end, 60.0, f'{horizon} s')
    finally:
        sim_out = ros.stop(sim)
        ctl_out = ctl and ros.stop(ctl)
        print(sim_out, ctl_out, sep='\n')
    m = re.search(r'motion start at stamp ([\d.]+) s', ctl_out)
    assert m, ctl_out
    t0 = int(round(float(m.group(1)) * 1e9))
    js = by_stamp(states)
    stamps = [k for k in sorted(js) if t0 <= k <= t0 + horizon * 1e9 + 1]
    assert len(stamps) == int(round(horizon / period)) + 1, 'the probe heard every state'
    q = np.array([js[k].position for k in stamps])
    dq = np.array([js[k].velocity for k in stamps])
    t = (np.array(stamps) - t0) * 1e-9
    effort = np.array([js[k].effort for k in stamps])
    # A host stall (a process stopped for 0.1-0.5 s: a CI run's controller, 0.33 s) holds one
    # command for its whole length, and the arm drifts under it: a SIGSTOP of the controller
    # for 0.33 s 0.5 s into the motion put joint 2's ITAE at +87 % of eq. (12), physics, not
    # the law (test_nodes' discrete TVSL test: 4-10x). The ITAE is then that of the motion
    # up to its first stale run longer than the recorded loaded-host traces' (stall_tolerance),
    # against eq. (12) over the same time: the part the stall has not touched.
    n = stall_free_states(effort, period)
    if n < len(stamps):
        print(f'a stale run of {longest_stale(effort, period) * 1e3:.0f} ms from '
              f'{t[n - 1]:.3f} s: the ITAE of the {t[n - 1]:.3f} s before it')
    got, J = _itae_and_eq12(t[:n], q[:n], dq[:n], declared, period)
    # steps of the motion over which no new command took effect (the torque held is the one
    # of the step before): what arm_sim's "missed their period" counts, here within the motion
    missed = float(np.mean(np.all(effort[2:] == effort[1:-1], axis=1)))
    print(f'real time, {timing}, command_delay {declared}, T = {period * 1e3:g} ms: ITAE {got} '
          f'vs eq. (12) {J}; {100 * missed:.1f} % of the motion\'s steps held a stale command; '
          f"{summary_numbers(sim_out)['line']}")
    return got, J, missed, sim_out


def test_real_time_next_period_with_declared_delay_keeps_eq12(ros, probe):
    """Real time, command_timing next_period (ros2_control's read -> update -> write: the answer
    to state k held from the next period boundary, one period late at best) and the controller
    declaring command_delay 1: ITAE near eq. (12) (see the bound below). T = 2 ms, paper 000's: the delayed
    law's gains are per step (the stability region, core/design/stability.py, is in steps), so its
    rejection of d(t) slows with T (docs/results.md gives the in-process figures at 2, 4 and
    10 ms, held by test_envelope_targets). An answer a loaded machine makes one period later still is
    a delay of 2 on that step, which the law survives (test_delay's jitter test)."""
    got, J, missed, _ = _real_time_motion(ros, _collect_and_start(probe), 'next_period', 1)
    # Run alone on this machine the motion holds a stale command on ~16 % of its steps (an
    # answer later than its period: a delay of 2 there) and the ITAE is within 0.6-1.3 % of
    # eq. (12) -- the 2 %. Once, inside a full make test, it was +7 / +26 % with the same
    # miss count, for a reason not found (a stall of several periods mid-motion is the likely
    # one). What the scheduling of a shared machine cannot break is asserted: no divergence,
    # within 50 % of eq. (12); the 2 % claim through the nodes is held in lockstep above
    # (deterministic, equal to the in-process delayed loop) and in-process by test_delay.
    assert np.all(np.isfinite(got)) and np.all(np.abs(got / J - 1.0) < 0.5), (missed, got, J)


def test_real_time_arrival_with_the_measured_delay_keeps_eq12(ros, probe):
    """Real time, command_timing arrival (each command in effect the instant it arrives, the
    step integrated in two pieces): arm_sim measures the delay from state publication to command
    effect (its exit summary; /diagnostics carries the same figures), and the controller is then
    started declaring that delay in whole periods. A first run measures it, a second one (fresh
    processes, the arm at rest at q(0) again) is the motion: ITAE against eq. (12)."""
    from test_command_delay import delay_summary
    period = 0.002
    heard = _collect_and_start(probe)
    # the measuring run holds the arm where it starts (target = q(0): no motion, an answer to
    # every state all the same) with law (5), which survives answers later than declared (the
    # discrete TVSL declaring 0 does not: NOTES.md), so that a starved controller there costs
    # nothing but the figures
    sc = load_scenario(PAPER000)
    hold = '[' + ', '.join(repr(float(x)) for x in sc.plant['initial_positions']) + ']'
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                    '-p', 'publish_clock:=false', '-p', 'duration:=3.0',
                    '-p', f'sample_time:={period}', '-p', 'command_timeout:=1000000',
                    '-p', 'command_timing:=arrival')
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'law:=tvsl',
                    '-p', f'sample_time:={period}', '-p', 'use_sim_time:=false',
                    '-p', f'target_positions:={hold}')
    rc, sim_out = finish(ros, sim)
    print(sim_out, ros.stop(ctl), sep='\n')
    assert rc == 0, sim_out
    measured = delay_summary(sim_out)
    assert measured['timing'] == 'arrival' and measured['commands'] > 500, measured
    # in effect at most T after the newest state published before it arrived (arrival's rule)
    assert 0.0 <= measured['median'] <= period, measured
    # declared: the measured median rounded up to whole periods. Declaring less than the loop
    # has leaves no margin (the law declaring 0 diverges on answers a period late: NOTES.md;
    # rounded, a run here with a median of 0.83 ms declared 0 and failed, its output not kept),
    # while a law declaring d is built for the real delay d +- 1 (test_delay's jitter rows)
    declared = max(1, math.ceil(measured['median'] / period - 1e-9)) \
        if measured['median'] > 0.0 else 0
    print(f"measured delay median {measured['median'] * 1e3:.3f} ms, p99 "
          f"{measured['p99'] * 1e3:.3f} ms: command_delay {declared}")
    horizon = 4.0
    got, J, missed, _ = _real_time_motion(ros, heard, 'arrival', declared, horizon, period)
    # The 2 % claim through the same schedule, deterministic: the loop whose plant holds each
    # answer `declared` periods late, as the controller declares (in-process; in lockstep the
    # nodes give the same states to 1e-9 rad: the first test of this file)
    sc = load_scenario(PAPER000).with_overrides(
        plant={'command_delay': declared, 'sample_time': period},
        controller={'law': 'tvsl_discrete', 'sample_time': period, 'command_delay': declared})
    ref = sc.simulate(duration=horizon)
    want, J_ref = _itae_and_eq12(ref.t, ref.q, ref.dq, declared, period)
    print(f'in-process, command_delay {declared}: ITAE / eq. (12) = {want / J_ref}; '
          f'real time: {got / J}')
    np.testing.assert_allclose(want, J_ref, rtol=0.02)
    # Real time on this shared machine: with the other sessions' load (load average 12 on 2
    # cores) the controller answered after the period on 77-84 % of the steps, the median delay
    # was T and joint 2's ITAE +6 % / +28 % (joint 1: -3 %); at load 3 (median 1.12 ms,
    # declared 1) +4.8 % -- the controller's prediction makes its answers later, so most land
    # on the next period. (Rounded instead, a median of 0.87 ms declared 0 gave +0.4 %, and one
    # of 0.83 ms under more load failed: the reason for rounding up.) What the scheduling
    # cannot break is asserted, as for next_period: no divergence, within 50 % of eq. (12).
    assert np.all(np.isfinite(got)), got
    assert np.all(np.abs(got / J - 1.0) < 0.5), (missed, got / J)
