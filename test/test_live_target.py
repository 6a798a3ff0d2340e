"""A new target set live in real time on a 7-joint URDF arm at 1 kHz (issue 24): the motion is
designed off the control path and keeps the acceleration limit from its first step.

arm_sim and smc_controller as separate processes over DDS (loopback), config/xarm7_tvsl.yaml
at T = 1 ms in real time (no disturbance, the robot recipe's command_delay 1 and
command_timing next_period), both at thread_priority 50 with the memory locked where the host
allows it (ros2_control_node's request; without the permission the nodes say so and run on).
The arm holds its start; then `target_positions` is set through the parameter service that
`ros2 param set` calls. What is asserted: the motion was designed in the controller's thread
(its log says from which state), the states from there to 50 ms into the motion were answered
(the running motion answered during the design; the few states Python's interpreter lock or
the host still skip are bounded below), and the peak of
|dde| over 20 ms windows (itae_report's measure, core/sim/metrics.py) from the motion's
first state stays at a_max, but for what one late command of the host costs (below). The
torque-feasible search itself and a late first command are in-process, deterministic, in
test_motion_start.py."""
from __future__ import annotations

import re
import time

import numpy as np
from sensor_msgs.msg import JointState

from tvsl_control.core.sim import metrics
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO
from test_nodes import CTL, SIM, Params, by_stamp, probe, stamp_ns, wait_until  # noqa: F401

XARM7 = str(REPO / 'config' / 'xarm7_tvsl.yaml')
PERIOD = 0.001
WINDOW_AFTER = 0.05  # s of the new motion in which every state must have been answered
RT = ('-p', 'thread_priority:=50', '-p', 'lock_memory:=true')


def test_live_target_in_real_time_keeps_a_max_from_the_first_step(ros, probe):
    sc = load_scenario(XARM7)
    q0 = list(sc.plant['initial_positions'])
    target = list(sc.controller['target_positions'])
    a_max = float(sc.controller['tvsl.a_max'][0])
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    params = Params(probe, 'smc_controller')
    probe.start()
    common = ('-p', f'sample_time:={PERIOD}', '-p', 'use_sim_time:=false', *RT)
    sim = ros.start(SIM, '--ros-args', '--params-file', XARM7, *common, '-p', 'lockstep:=false',
                    '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                    '-p', 'command_timing:=next_period', '-p', 'command_timeout:=1000000',
                    '-p', f'disturbance.amplitude:={[0.0] * 7}')
    ctl = None
    try:
        wait_until(lambda: states, 30.0, 'joint_states in real time')
        ctl = ros.start(CTL, '--ros-args', '--params-file', XARM7, *common,
                        '-p', 'command_delay:=1', '-p', f'target_positions:={q0}')
        wait_until(lambda: refs, 30.0, 'the first answer of the controller')
        time.sleep(1.0)  # holding its start
        r = params.set('target_positions', target)
        assert r.successful, r.reason
        set_at = stamp_ns(states[-1][1])
        wait_until(lambda: stamp_ns(states[-1][1]) >= set_at + int(2.0e9), 30.0,
                   '2 s of the new motion')
    finally:
        ctl_out = ctl and ros.stop(ctl)
        sim_out = ros.stop(sim)
    print(ctl_out, sim_out, sep='\n')
    assert 'diverged' not in sim_out
    starts = re.findall(r'motion start at stamp ([\d.]+) s', ctl_out)
    ahead = re.findall(r'designed ahead from the state at stamp ([\d.]+) s', ctl_out)
    # the hold at q0 (the activation's first motion: in the callback), then the target
    assert len(starts) == 2 and len(ahead) == 1, ctl_out
    t0 = int(round(float(starts[1]) * 1e9))
    since = int(round(float(ahead[0]) * 1e9))
    assert since < t0 <= since + int(0.2e9)
    assert re.search(r'1 motions designed ahead', ctl_out), ctl_out

    js, answered = by_stamp(states), set(by_stamp(refs))
    window = [k for k in sorted(js) if since <= k <= t0 + int(WINDOW_AFTER * 1e9)]
    assert len(window) >= (t0 - since) / (PERIOD * 1e9) + WINDOW_AFTER / PERIOD, \
        'arm_sim published every state of the window'
    missed = [round((k - t0) * 1e-6, 3) for k in window if k not in answered]
    gaps = re.search(r'(\d+) stamp gaps', ctl_out)
    print(f'states not answered around the motion start (ms from t0): {missed}; stamp gaps '
          f'of the whole run: {gaps and gaps.group(1)} in {len(js)} states')
    # A design in the callback skipped 2-5 states in a row here (2-5 ms of torque search), 6-34
    # ms on the loaded host, every time. In its thread the running motion answers;
    # what is left is Python's: the design holds the interpreter while a FIFO 50 thread of
    # either node preempts it on its core, and the loop then waits for the interpreter (up to
    # ~1-4 ms measured, now and then). The host also skips a state now and then at FIFO 50 on
    # these 2 cores (~1 a second on a quiet host, the controller's own count; more when other
    # jobs load it), with or without a design. So the bound is the same run's own: around
    # the start no more unanswered states, and no longer run of them, than in the worst
    # stretch of as many states of the motion after the window, plus 3 (a design in the
    # callback skipped 2-5 in a row each time on a quiet host, 6-34 on the issue's).
    later = [k not in answered for k in sorted(js) if t0 + int(2 * WINDOW_AFTER * 1e9) <= k]
    assert len(later) >= 10 * len(window), 'the motion after the window, to measure the host'

    def longest(flags):
        run = best = 0
        for f in flags:
            run = run + 1 if f else 0
            best = max(best, run)
        return best
    n = len(window)
    counts = np.convolve(np.array(later, dtype=int), np.ones(n, dtype=int), 'valid')
    worst_count = int(counts.max())
    worst_run = longest(later)
    here = [k not in answered for k in window]
    print(f'unanswered after the window: {sum(later)} of {len(later)} states, at most '
          f'{worst_count} in {n} in a row-window, longest run {worst_run}; around the start '
          f'{len(missed)}, longest run {longest(here)}')
    assert len(missed) <= worst_count + 3 and longest(here) <= worst_run + 3, \
        f'states not answered around the motion start (ms): {missed}'

    motion = [k for k in sorted(js) if t0 <= k <= t0 + int(1.5e9)]
    t = np.array([(k - t0) * 1e-9 for k in motion])
    q = np.array([js[k].position for k in motion])
    dq = np.array([js[k].velocity for k in motion])
    m = metrics.evaluate(t, q, dq, np.array(target), np.zeros(7))
    peak = m.max_abs_acceleration / a_max
    print(f'peak windowed |dde| / a_max per joint {np.round(peak, 4)}; '
          f'states {len(motion)}, answered around the start: {len(window) - len(missed)} of '
          f'{len(window)}')
    # itae_report's verdict is 1.02 a_max; measured here 0.999 a_max in most runs. One command
    # held a period too long in the motion's first 20 ms (the host's skipped state, above) has
    # the law catch up one period of a_max within the window: 1 + T / 20 ms = 1.05 (measured
    # 1.049); the design in the callback cost 1.05-1.3 here and 1.30-2.19 on the host.
    # Bound: one such period and half of another.
    assert np.all(peak <= 1.0 + 1.5 * PERIOD / 0.02), peak
