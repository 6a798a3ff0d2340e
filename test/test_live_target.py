"""A new target set live, and a trajectory's points, in real time on a 7-joint URDF arm at 1 kHz
(issue 24): each motion is designed off the control path, and a new target's motion keeps the
acceleration limit from its first step.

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
test_motion_start.py. The same holds the motions of a trajectory's points (the second test)."""
from __future__ import annotations

import re
import time

import numpy as np
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from tvsl_control.core.sim import metrics
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO
from test_nodes import CTL, SIM, Params, by_stamp, probe, stamp_ns, wait_until  # noqa: F401
from test_trajectory_nodes import traj_msg

XARM7 = str(REPO / 'config' / 'xarm7_tvsl.yaml')
PERIOD = 0.001
WINDOW_AFTER = 0.05  # s of the new motion in which every state must have been answered
RT = ('-p', 'thread_priority:=50', '-p', 'lock_memory:=true')
COMMON = ('-p', f'sample_time:={PERIOD}', '-p', 'use_sim_time:=false', *RT)
POINT_TIMES = (1.5, 3.0, 4.5)  # [s] time_from_start of the trajectory's points
#: states in a row a design in the thread may still leave unanswered beyond the host's own
#: longest run: it shares the interpreter lock with the loop (measured: 3 in a row once in
#: ~12 live-target runs, right after the design started; at most 1 around a trajectory's starts)
LOCK_ALLOWANCE = 3


def _start_sim(ros):
    """arm_sim in real time, the robot recipe's command_timing, no disturbance, no end."""
    return ros.start(SIM, '--ros-args', '--params-file', XARM7, *COMMON, '-p', 'lockstep:=false',
                     '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                     '-p', 'command_timing:=next_period', '-p', 'command_timeout:=1000000',
                     '-p', f'disturbance.amplitude:={[0.0] * 7}')


def _start_holding(ros, q0):
    """smc_controller in real time (the robot recipe's command_delay 1), holding q0."""
    return ros.start(CTL, '--ros-args', '--params-file', XARM7, *COMMON,
                     '-p', 'command_delay:=1', '-p', f'target_positions:={q0}')


def _run_holding(ros, q0, states, refs, act, seconds: float, what: str) -> str:
    """arm_sim and smc_controller holding q0 in real time; once the controller answers,
    `act()`, then `seconds` more of states. The controller's output."""
    sim = _start_sim(ros)
    ctl = None
    try:
        wait_until(lambda: states, 30.0, 'joint_states in real time')
        ctl = _start_holding(ros, q0)
        wait_until(lambda: refs, 30.0, 'the first answer of the controller')
        act()
        since = stamp_ns(states[-1][1])
        wait_until(lambda: stamp_ns(states[-1][1]) >= since + int(seconds * 1e9), 30.0, what)
    finally:
        ctl_out = ctl and ros.stop(ctl)
        sim_out = ros.stop(sim)
    print(ctl_out, sim_out, sep='\n')
    assert 'diverged' not in sim_out
    return ctl_out


def _longest(flags) -> int:
    run = best = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def _host_run(js, answered, after_ns: int, n: int) -> int:
    """The longest run of unanswered states from stamp `after_ns` to the last one answered
    (at least 10 n states): what the host alone skips in a row in this run. (The states after
    the controller stopped are not the host's: they would make the bound vacuous.)"""
    last = max(answered)
    later = [k not in answered for k in sorted(js) if after_ns <= k <= last]
    assert len(later) >= 10 * n, 'the motion after the window, to measure the host'
    print(f'unanswered from {after_ns * 1e-9:.3f} s to the last answer: {sum(later)} of '
          f'{len(later)} states, longest run {_longest(later)}')
    return _longest(later)


def test_live_target_in_real_time_keeps_a_max_from_the_first_step(ros, probe):
    sc = load_scenario(XARM7)
    q0 = list(sc.plant['initial_positions'])
    target = list(sc.controller['target_positions'])
    a_max = float(sc.controller['tvsl.a_max'][0])
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    params = Params(probe, 'smc_controller')
    probe.start()

    def set_target():
        time.sleep(1.0)  # holding its start
        r = params.set('target_positions', target)
        assert r.successful, r.reason
    ctl_out = _run_holding(ros, q0, states, refs, set_target, 2.0,
                           '2 s of the new motion')
    starts = re.findall(r'motion start at stamp ([\d.]+) s', ctl_out)
    ahead = re.findall(r'designed ahead from the state at stamp ([\d.]+) s', ctl_out)
    # the hold at q0 (the activation's first motion), then the target: both designed ahead
    assert len(starts) == 2 and len(ahead) == 2, ctl_out
    t0 = int(round(float(starts[1]) * 1e9))
    since = int(round(float(ahead[1]) * 1e9))
    assert since < t0 <= since + int(0.2e9)
    assert re.search(r'2 motions designed ahead', ctl_out), ctl_out
    assert 'not answered meanwhile' in ctl_out and 'the running motion answered meanwhile' \
        in ctl_out, ctl_out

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
    # jobs load it), scattered, with or without a design: their count around a start is the
    # host's moment (7 scattered over 65 ms measured once, 0-2 usually). A stall is a run of
    # them. So the bound is the same run's own: around the start no longer run of unanswered
    # states than the host leaves in a row in the motion after the window, plus LOCK_ALLOWANCE
    # (a design in the callback skipped 2-5 in a row each time on a quiet host, 6-34 on the
    # issue's; the log lines above tell that the design ran in the thread).
    worst_run = _host_run(js, answered, t0 + int(2 * WINDOW_AFTER * 1e9), len(window))
    here = [k not in answered for k in window]
    print(f'around the start {len(missed)} unanswered, longest run {_longest(here)}')
    assert _longest(here) <= worst_run + LOCK_ALLOWANCE, \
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


def test_a_trajectory_in_real_time_designs_each_point_ahead(ros, probe):
    """tvsl_discrete on the xArm7 at 1 kHz in real time, a JointTrajectory of three points on
    ~/joint_trajectory (each point a set-point motion, started where the segment towards it
    starts: 0, 1.5 and 3 s after the take-in): every motion is designed in the controller's
    thread, the running motion answering meanwhile, and around each start no longer run of
    states goes unanswered than the host leaves in a row elsewhere in the run, plus
    LOCK_ALLOWANCE (the bound of the test above). In the callback the motions from rest skipped
    4-6 states in a row each on a quiet host."""
    sc = load_scenario(XARM7)
    q0 = list(sc.plant['initial_positions'])
    target = list(sc.controller['target_positions'])
    mid = [0.5 * (a + b) for a, b in zip(q0, target)]
    points = [(t, q, [], []) for t, q in zip(POINT_TIMES, (mid, target, q0))]
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    pub = probe.node.create_publisher(JointTrajectory, 'smc_controller/joint_trajectory',
                                      QoSProfile(depth=10))
    probe.start()

    def send():
        wait_until(lambda: pub.get_subscription_count() > 0, 30.0, 'the trajectory subscriber')
        pub.publish(traj_msg([f'joint{i}' for i in range(1, 8)], points))
    ctl_out = _run_holding(ros, q0, states, refs, send, 6.5,
                           'the trajectory and 3.5 s of its last motion')
    assert 'refused' not in ctl_out
    starts = [int(round(float(x) * 1e9)) for x in
              re.findall(r'motion start at stamp ([\d.]+) s', ctl_out)]
    ahead = [int(round(float(x) * 1e9)) for x in
             re.findall(r'designed ahead from the state at stamp ([\d.]+) s', ctl_out)]
    taken = re.findall(r'trajectory taken in at stamp ([\d.]+) s', ctl_out)
    # the activation's hold at q0, then one motion per point, each designed ahead
    assert len(starts) == 4 and len(ahead) == 4 and len(taken) == 1, ctl_out
    assert re.search(r'4 motions designed ahead', ctl_out), ctl_out
    assert int(round(float(taken[0]) * 1e9)) == starts[1]
    js, answered = by_stamp(states), set(by_stamp(refs))
    take_in = ahead[1]  # the state the trajectory became due at: its first motion's design
    for k, (t0, since) in enumerate(zip(starts[1:], ahead[1:])):
        due = take_in + int(round((0.0, *POINT_TIMES[:-1])[k] * 1e9))
        assert due <= since < t0 <= since + int(0.2e9), (k, due, since, t0)
    windows = [[s for s in sorted(js) if since <= s <= t0 + int(WINDOW_AFTER * 1e9)]
               for t0, since in zip(starts[1:], ahead[1:])]
    n = max(len(w) for w in windows)
    worst_run = _host_run(js, answered, starts[-1] + int(2 * WINDOW_AFTER * 1e9), n)
    for t0, w in zip(starts[1:], windows):
        here = [s not in answered for s in w]
        print(f'motion at {t0 * 1e-9:.3f} s: {sum(here)} of {len(w)} states unanswered from '
              f'its design state to {WINDOW_AFTER * 1e3:.0f} ms in, longest run {_longest(here)}'
              f' (ms from the start: {[(s - t0) * 1e-6 for s in w if s not in answered]})')
        assert _longest(here) <= worst_run + LOCK_ALLOWANCE, t0
    q_end = np.array(js[max(k for k in js if k in answered)].position)
    print(f'final error {q_end - np.array(q0)}')
    # the last motion (0.5-0.8 rad) for 3.5 s: 9e-5 to 1.5e-2 rad measured (how long its start
    # waited for the design, the host); the bound says only that the arm reached the point
    assert np.abs(q_end - np.array(q0)).max() < 0.05
