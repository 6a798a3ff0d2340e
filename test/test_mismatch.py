"""Configuration mismatches between the nodes that used to be silent, over DDS (real processes):
a controller for other joints than arm_sim commands (lockstep waited for ever after one
warning), and a controller whose sample_time is not the plant's period (one throttled warning
for a thousand stamp gaps)."""
from __future__ import annotations

import codecs
import os
import re
import select
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from test_lifecycle import probe  # noqa: F401 -- the fixture
from test_nodes import PAPER000, stamp_ns, wait_until

SIM = 'tvsl_control.nodes.arm_sim'
CTL = 'tvsl_control.nodes.smc_controller'
WARN_EVERY = 2.0  # s: the nodes' throttle period of a repeated message
STAMP = re.compile(r'\] \[(\d+\.\d+)\] \[')
SIM_WAITS = ("lockstep: waiting for a command of 2 values for state 0 (t = 0 s), one per joint "
             "['joint1', 'joint2']; the controller answered with 1 values")
CTL_TAKEN = ("the plant has not taken the command that answered it (1 values, for joints "
             "['joint1'])")


class LiveOutput:
    """What a process from `ros.start` has printed so far, read as it comes without blocking
    (select + os.read on its pipe); stop() adds what ros.stop reads after it."""

    def __init__(self, proc):
        self.proc, self.text = proc, ''
        self._decode = codecs.getincrementaldecoder('utf-8')(errors='replace').decode

    def read(self) -> str:
        if self.proc.stdout.closed:      # stopped: all of it is in text
            return self.text
        fd = self.proc.stdout.fileno()
        while select.select([fd], [], [], 0)[0]:
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                break
            self.text += self._decode(chunk)
        return self.text

    def stamps(self, what: str) -> list:
        """The log stamps [s, system time] of the lines holding `what` (ERROR lines)."""
        return [float(STAMP.search(ln)[1]) for ln in self.read().splitlines()
                if '[ERROR]' in ln and what in ln]

    def stop(self, ros) -> str:
        self.text = self.read() + ros.stop(self.proc)
        return self.text


def test_joints_mismatch_is_a_repeated_error_on_both_sides(ros, probe):
    """arm_sim commands joint1 and joint2, the controller only joint1 (the other locked where
    measured, a legal set-up for a gripper): every answer has one value for two joints. In
    lockstep arm_sim re-sends state 0 for ever; both nodes say so as an error naming the
    joints, again after the throttle period, and nothing moves."""
    states = probe.collect(JointState, 'joint_states')
    commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '-p', 'joints:=[joint1]', '-p', 'use_sim_time:=false',
                    '-p', 'state_timeout:=1000000')
    # the controller answers state 0 once (a re-send is a duplicate): the probe must hear its
    # commands before arm_sim starts (a CI run's probe matched after that one answer)
    wait_until(lambda: probe.subs['effort_controller/commands'].get_publisher_count() > 0,
               30.0, "the controller's commands publisher")
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'publish_clock:=false',
                    '-p', 'wait_for_subscribers:=2', '-p', 'duration:=1.0')
    sim_out, ctl_out = LiveOutput(sim), LiveOutput(ctl)
    to_monotonic = time.monotonic() - time.time()   # the log stamps are system time
    # re-sends of state 0 every 0.2 s; arm_sim says it at each, the controller from the 3rd
    # copy (0.6 s), each at most once per WARN_EVERY. The windows come from the run: each
    # side's first error as it was logged, then copies of state 0 seen here -- arm_sim logs
    # before it re-sends, so the second of its re-sends that reach this process 2 s after its
    # first line or later was published after its second line was due (a third: slack for one
    # copy delivered late); the controller's second line, whenever its stalls let it come
    wait_until(lambda: commands, 30.0, 'the first answer')
    wait_until(lambda: sim_out.stamps(SIM_WAITS) and ctl_out.stamps(CTL_TAKEN), 30.0,
               'the first error on each side')
    due = sim_out.stamps(SIM_WAITS)[0] + WARN_EVERY + to_monotonic
    wait_until(lambda: sum(t >= due for t, _ in list(states)) >= 3, 30.0,
               'three re-sends of state 0 after the throttle period', step=0.05)
    sim_lines = sim_out.stamps(SIM_WAITS)
    wait_until(lambda: len(ctl_out.stamps(CTL_TAKEN)) >= 2, 30.0,
               "the controller's second error", step=0.05)
    sim_text = sim_out.stop(ros)
    ctl_text = ctl_out.stop(ros)
    print(sim_text, ctl_text)
    assert {stamp_ns(m) for _, m in states} == {0}, 'lockstep advanced on a bad command'
    assert commands and all(len(m.data) == 1 for _, m in commands)
    # again after the throttle period, not sooner (a throttle of half of it: 1 s apart), and
    # by the re-sends above (of twice it: one line by then)
    assert len(sim_lines) >= 2, sim_text
    assert "expected 2: one per commanded joint ['joint1', 'joint2']" in sim_text, sim_text
    for stamps in (sim_out.stamps(SIM_WAITS), ctl_out.stamps(CTL_TAKEN)):
        assert all(b - a >= WARN_EVERY for a, b in zip(stamps, stamps[1:])), stamps
    waits, taken = sim_out.stamps(SIM_WAITS), ctl_out.stamps(CTL_TAKEN)
    # throttled: not one line per re-send
    resends = int(re.search(r'(\d+) re-sends', sim_text).group(1))
    assert len(waits) < resends and len(taken) < resends, (len(waits), len(taken), resends)


def test_sample_time_mismatch_is_one_message_naming_both_and_counted(ros, probe):
    """arm_sim in lockstep at T = 1 ms, the controller at sample_time 2 ms: every state comes
    T / 2 too soon, a stamp gap (T / 2 was not one: nothing was said at all). One warning names
    both periods -- not one per throttle period of the run, which lasts longer than that --
    and /diagnostics and the exit summary count the gaps and give the spacing."""
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000)
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '-p', 'sample_time:=0.001',
                    '-p', 'duration:=60.0', '-p', 'wait_for_subscribers:=1')
    wait_until(lambda: commands, 30.0, 'the first answer')
    wait_until(lambda: time.monotonic() - commands[0][0] > WARN_EVERY + 0.5, 30.0,
               'a run longer than the throttle period', step=0.1)
    wait_until(lambda: any(s.name.startswith('smc_controller') and
                           any(v.key == 'last stamp gap [s]' for v in s.values)
                           for _, d in diags for s in d.status), 10.0, 'a gap report')
    ros.stop(sim)
    ctl_out = ros.stop(ctl)
    print(ctl_out)
    said = [ln for ln in ctl_out.splitlines()
            if 'joint_states stamps advanced by 0.001 s where sample_time is 0.002 s' in ln]
    assert len(said) == 1, ctl_out
    gaps = int(re.search(r'(\d+) stamp gaps \(stamps 0.001 s apart at the last gap, '
                         r'sample_time 0.002 s\)', ctl_out).group(1))
    answered = int(re.search(r'answered (\d+) states', ctl_out).group(1))
    assert gaps == answered - 1 and gaps > 100, (gaps, answered)  # all but the motion's first
    reports = [{v.key: v.value for v in s.values} | {'message': s.message}
               for _, d in diags for s in d.status if s.name.startswith('smc_controller')]
    last = [r for r in reports if 'last stamp gap [s]' in r]
    assert last[-1]['last stamp gap [s]'] == '0.001' and last[-1]['sample_time [s]'] == '0.002'
    assert any('stamps 0.001 s apart at the last gap, sample_time 0.002 s' in r['message']
               for r in last), last
    assert int(last[-1]['stamp gaps']) > 100

if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))
