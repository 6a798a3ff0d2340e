"""The README's robot recipe in real time at 1 kHz on a host kept loaded by two busy loops
(issue 24): law tvsl_discrete declaring command_delay 1, arm_sim holding each answer from the
next period boundary (command_timing next_period, ros2_control's read -> update -> write), the
ordinary scheduler. Separate processes over DDS on loopback.

A loaded host holds stale commands for many periods in a row (79-89 % of the steps in the
traces recorded here, tvsl_control/data/timing), so what this run can assert is what no
scheduling may break: the arm does not diverge, the torque stays bounded and the arm converges
as designed. The ITAE under such timing is held deterministically in-process on the recorded
traces (test_timing_faults.py). A stall of the host (a process stopped for 0.1-0.5 s) holds one
command for hundreds of periods, longer than any stale run of those traces: the bounds below are
then those of the same loop in-process on the run's own stale steps (stall_tolerance.py)."""
import re

import subprocess
import sys

import numpy as np
from sensor_msgs.msg import JointState

from tvsl_control.core.sim.scenario import load_scenario

from stall_tolerance import TRACED_STALE, longest_stale, recovering, replay
from test_nodes import (CTL, PAPER000, SIM, by_stamp, finish, probe, stamp_ns,  # noqa: F401
                        wait_until)

PERIOD = 0.001
DURATION = 5.0


def _busy_loops(n: int = 2) -> list:
    """n CPU-bound loops at the ordinary scheduler (never real-time priority here)."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def test_recipe_on_a_loaded_host_converges_with_bounded_torque(ros, probe):
    states = probe.collect(JointState, 'joint_states')
    refs = probe.collect(JointState, 'smc_controller/reference')
    probe.start()
    loops = _busy_loops()
    ctl = None
    try:
        # arm_sim first, and the controller once the probe hears it: the probe then has every
        # state of the motion (which starts, brakes off, with the controller's first answer);
        # a controller started beside arm_sim can take state 0 before the probe has matched
        sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                        '-p', 'publish_clock:=false', '-p', 'duration:=0.0',
                        '-p', f'sample_time:={PERIOD}', '-p', 'command_timeout:=1000000',
                        '-p', 'command_timing:=next_period')
        wait_until(lambda: states, 30.0, 'joint_states in real time')
        ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'law:=tvsl_discrete',
                        '-p', f'sample_time:={PERIOD}', '-p', 'command_delay:=1',
                        '-p', 'use_sim_time:=false')
        wait_until(lambda: refs, 30.0, 'the first answer of the controller')
        # the motion starts at or before the first reference the probe heard
        end = stamp_ns(refs[0][1]) + int(round(DURATION * 1e9))
        # real time on a loaded host: arm_sim may run slower than real time; 6x its length
        wait_until(lambda: states and stamp_ns(states[-1][1]) >= end, 6 * DURATION + 30,
                   f'{DURATION} s of motion')
    finally:
        for p in loops:
            p.kill()
            p.wait()
        ctl_out = ctl and ros.stop(ctl)
        sim_out = ros.stop(sim)
    print(sim_out, ctl_out, sep='\n')
    assert 'diverged' not in sim_out, sim_out
    assert sim.returncode == 0 and ': stopped:' in sim_out, sim_out
    m = re.search(r'motion start at stamp ([\d.]+) s', ctl_out or '')
    assert m, ctl_out
    t0 = int(round(float(m.group(1)) * 1e9))
    end = t0 + int(round(DURATION * 1e9))
    js = by_stamp(states)
    q_end = np.array(js[end].position)
    effort = np.array([m.effort for _, m in states])
    assert np.all(np.isfinite(effort)) and np.all(np.isfinite(q_end)), q_end

    # The reference: the same scenario in-process, every answer one period late (the timing
    # the controller declares), at the same T.
    sc = load_scenario(PAPER000).with_overrides(
        plant={'command_delay': 1, 'sample_time': PERIOD},
        controller={'law': 'tvsl_discrete', 'command_delay': 1, 'sample_time': PERIOD})
    ref = sc.simulate(duration=DURATION)
    q_d = np.array(sc.controller['target_positions'])
    u_ref = np.max(np.abs(ref.u), axis=0)
    e_ref = np.abs(ref.q[-1] - q_d)
    e_end = np.abs(q_end - q_d)
    print(f'max |u| {np.max(np.abs(effort), axis=0)} (in-process {u_ref}); |e(end)| {e_end} '
          f'(in-process {e_ref})')
    # Bounded: a stale command repeated is a torque the law already chose, and the law's
    # correction over a measured hold is spread over that hold, so the peak stays near the
    # designed motion's; twice it leaves room for the disturbance's share. A diverging run
    # here reached 1e69 rad. Converged as designed: the error at the end within twice the
    # designed loop's plus 10 mrad (joint 1 is still on its exponential tail, c_f = 1/s:
    # 0.09 rad at 5 s in-process).
    # A host stall is beyond that claim: one command held for the whole stall, and the arm
    # drifts under it. In-process (this scenario, core/sim/loop.py on timing_trace.stall), a
    # 0.33 s stall puts the peak at 1.5-8x the designed motion's and joint 2's final error up
    # to 16 mrad, depending on where in the motion it falls (0.1 s: 1.0x); arm_sim's records
    # of 0.33 s SIGSTOPs of the controller: 2.5x, 3.2x, 8.4x. In-process every step above twice
    # the designed peak lies 12-50 periods after the stall, while the law's hold length is
    # forgotten (stall_tolerance.recovering: 83 periods for 330). So the torque bound holds on
    # every step outside such a recovery, and the final error is the same loop's in-process on
    # the run's own stale steps (stall_tolerance.replay) when the run had a stale run longer
    # than the recorded loaded-host traces'.
    motion = [k for k in sorted(js) if t0 <= k <= end]
    assert len(motion) == int(round(DURATION / PERIOD)) + 1, \
        'the probe heard every state of the motion'
    run_effort = np.array([js[k].effort for k in motion])
    stale = longest_stale(run_effort, PERIOD)
    held = run_effort[1:]  # over each step of the motion
    calm = ~recovering(run_effort, PERIOD)
    print(f'longest stale run {stale * 1e3:.0f} ms; {np.count_nonzero(~calm)} steps in a '
          f'recovery; max |u| elsewhere {np.max(np.abs(held[calm]), axis=0)}')
    peak = np.argmax(np.where(calm[:, None], np.abs(held), 0.0), axis=0)
    k = int(peak[0])
    # where the peak fell and what the plant held before it (1: the step before's torque
    # again, a stale step), so that a failure on a loaded CI host says what timing caused it
    where = (f'peak at steps {peak.tolist()} of {len(held)} ({PERIOD * 1e3:g} ms); stale flags '
             f'of the 20 steps before joint 1\'s: '
             f'{[int(np.all(held[i] == held[i - 1])) for i in range(max(1, k - 20), k + 1)]}; '
             f'first nonzero torque at step {int(np.argmax(np.any(held != 0.0, axis=1)))}')
    assert np.all(np.max(np.abs(held[calm]), axis=0) <= 2.0 * u_ref), \
        (np.max(np.abs(held[calm]), axis=0), u_ref, where)
    if stale > TRACED_STALE:
        rep = replay(sc, run_effort, 1, PERIOD)
        e_ref = np.maximum(e_ref, np.abs(rep.q[-1] - q_d))
        print(f'in-process on the run\'s stale steps: max |u| {np.max(np.abs(rep.u), axis=0)}, '
              f'|e(end)| {np.abs(rep.q[-1] - q_d)}')
    before = np.array([js[k].effort for k in sorted(js) if k < t0])  # braked: zeros
    assert not before.size or not np.any(before)
    assert np.all(e_end <= 2.0 * e_ref + 0.01), (e_end, e_ref)
