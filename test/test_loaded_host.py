"""The README's robot recipe in real time at 1 kHz on a host kept loaded by two busy loops
(issue 24): law tvsl_discrete declaring command_delay 1, arm_sim holding each answer from the
next period boundary (command_timing next_period, ros2_control's read -> update -> write), the
ordinary scheduler. Separate processes over DDS on loopback.

A loaded host holds stale commands for many periods in a row (79-89 % of the steps in the
traces recorded here, tvsl_control/data/timing), so what this run can assert is what no
scheduling may break: the arm does not diverge, the torque stays bounded and the arm converges
as designed. The ITAE under such timing is held deterministically in-process on the recorded
traces (test_timing_faults.py)."""
import subprocess
import sys

import numpy as np
from sensor_msgs.msg import JointState

from tvsl_control.core.sim.scenario import load_scenario

from test_nodes import CTL, PAPER000, SIM, finish, probe, stamp_ns, wait_until  # noqa: F401

PERIOD = 0.001
DURATION = 5.0


def _busy_loops(n: int = 2) -> list:
    """n CPU-bound loops at the ordinary scheduler (never real-time priority here)."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def test_recipe_on_a_loaded_host_converges_with_bounded_torque(ros, probe):
    states = probe.collect(JointState, 'joint_states')
    probe.start()
    loops = _busy_loops()
    ctl = None
    try:
        sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'lockstep:=false',
                        '-p', 'publish_clock:=false', '-p', f'duration:={DURATION}',
                        '-p', f'sample_time:={PERIOD}', '-p', 'command_timeout:=1000000',
                        '-p', 'command_timing:=next_period', '-p', 'wait_for_subscribers:=1')
        ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'law:=tvsl_discrete',
                        '-p', f'sample_time:={PERIOD}', '-p', 'command_delay:=1',
                        '-p', 'use_sim_time:=false')
        # real time on a loaded host: arm_sim may run slower than real time; 6x its length
        rc, sim_out = finish(ros, sim, timeout=6 * DURATION + 30)
    finally:
        for p in loops:
            p.kill()
            p.wait()
        ctl_out = ctl and ros.stop(ctl)
    print(sim_out, ctl_out, sep='\n')
    assert 'diverged' not in sim_out, sim_out
    assert rc == 0 and ': finished:' in sim_out, sim_out
    wait_until(lambda: states and stamp_ns(states[-1][1]) >= (DURATION - PERIOD) * 1e9, 10.0,
               'the last state')
    q_end = np.array(states[-1][1].position)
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
    # here reached 1e69 rad.
    assert np.all(np.max(np.abs(effort), axis=0) <= 2.0 * u_ref), (effort.max(axis=0), u_ref)
    # Converged as designed: the error at the end within twice the designed loop's plus 10 mrad
    # (joint 1 is still on its exponential tail, c_f = 1/s: 0.09 rad at 5 s in-process).
    assert np.all(e_end <= 2.0 * e_ref + 0.01), (e_end, e_ref)
