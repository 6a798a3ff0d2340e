"""Lifecycle requests invalid for the node's state, over DDS: answered ``success: false``, the
node stays where it was and goes on (rclcpp's managed nodes do; rclpy's ``~/change_state``
raised RCLError 'Transition is not registered' out of the executor and the process died). The
valid ``shutdown`` transition ends the process cleanly after its stop command.

The requests are what ``ros2 lifecycle set`` and rclcpp's lifecycle clients send: a
lifecycle_msgs/srv/ChangeState call with the transition id (and, for one, the label).
"""
from __future__ import annotations

import sys

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState

from test_lifecycle import Lifecycle, Plant, drive, paper000_gravity, start_controller
from test_nodes import Probe

T = Transition
# every primary transition (rcl's lifecycle graph), TRANSITION_CREATE, one of the internal
# ON_* transitions and an id nothing has
ALL = (T.TRANSITION_CREATE, T.TRANSITION_CONFIGURE, T.TRANSITION_CLEANUP, T.TRANSITION_ACTIVATE,
       T.TRANSITION_DEACTIVATE, T.TRANSITION_UNCONFIGURED_SHUTDOWN,
       T.TRANSITION_INACTIVE_SHUTDOWN, T.TRANSITION_ACTIVE_SHUTDOWN,
       T.TRANSITION_ON_CONFIGURE_SUCCESS, 77)
VALID = {'unconfigured': {T.TRANSITION_CONFIGURE, T.TRANSITION_UNCONFIGURED_SHUTDOWN},
         'inactive': {T.TRANSITION_CLEANUP, T.TRANSITION_ACTIVATE,
                      T.TRANSITION_INACTIVE_SHUTDOWN},
         'active': {T.TRANSITION_DEACTIVATE, T.TRANSITION_ACTIVE_SHUTDOWN}}


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


def refused(life: Lifecycle, transition: Transition, tries: int = 3) -> bool:
    """True when the node answered success false. An invalid request changes nothing, so one
    whose answer was lost (see Lifecycle._call) is sent again."""
    for _ in range(tries):
        got = life._call(life.change, ChangeState.Request(transition=transition), timeout=5.0)
        if got is not None:
            return not got.success
    raise AssertionError(f'no answer to transition {transition.id} in {tries} tries')


def shut_down(life: Lifecycle, transition: Transition) -> None:
    """Send `transition` (a shutdown) once; an answer that came must be success. The node then
    ends: its exit is the proof even when the answer is lost with the process."""
    got = life._call(life.change, ChangeState.Request(transition=transition), timeout=10.0)
    assert got is None or got.success


def refuse_all_invalid(life: Lifecycle, ctl, state: str) -> None:
    assert life.state() == state
    for tid in ALL:
        if tid in VALID[state]:
            continue
        assert refused(life, Transition(id=tid)), (state, tid)
        assert ctl.poll() is None, f'the node died on transition {tid} in {state}'
        assert life.state() == state, (state, tid)


def test_invalid_transitions_are_refused_in_every_state_and_shutdown_ends(ros, probe):
    plant = Plant(probe)
    life = Lifecycle(probe)
    probe.start()
    ctl = start_controller(ros, '-p', 'autostart:=false')
    q0 = np.array([3.9269908169872414, 1.4959965017094252])
    refuse_all_invalid(life, ctl, 'unconfigured')
    # a label the state has no transition for (rclpy answered that one already)
    assert refused(life, Transition(label='activate'))
    plant.unanswered(q0, seconds=0.3)
    assert life.set(T.TRANSITION_CONFIGURE)
    refuse_all_invalid(life, ctl, 'inactive')
    plant.unanswered(q0, seconds=0.3)
    assert life.set(T.TRANSITION_ACTIVATE)
    drive(plant, steps=2)
    # 'configure' while active (the case) and every other invalid one; the node keeps
    # answering the states of the running motion
    refuse_all_invalid(life, ctl, 'active')
    q = drive(plant, steps=3)
    n = len(plant.commands)
    # shutdown (valid): the stop command (hold at the last measured q), finalized, exit 0
    shut_down(life, Transition(id=T.TRANSITION_ACTIVE_SHUTDOWN))
    ctl.wait(timeout=30)
    out = ros.stop(ctl)
    print(out)
    assert ctl.returncode == 0, out
    assert len(plant.commands) == n + 1, 'one stop command, none at exit'
    np.testing.assert_allclose(plant.commands[-1][1].data, paper000_gravity(q), rtol=0,
                               atol=1e-9)
    assert 'shutdown: published the hold torque' in out, out
    assert 'Traceback' not in out and 'RCLError' not in out, out
    assert out.count('refused lifecycle transition') == sum(
        len([t for t in ALL if t not in VALID[s]]) for s in VALID) + 1, out


def test_after_a_failed_configure_activate_is_refused_and_shutdown_ends(ros, probe):
    plant = Plant(probe)
    life = Lifecycle(probe)
    probe.start()
    ctl = start_controller(ros, '-p', 'autostart:=false', '-p', 'target_positions:=[1.0]')
    assert not life.set(T.TRANSITION_CONFIGURE)  # 1 value for 2 joints: configure fails
    refuse_all_invalid(life, ctl, 'unconfigured')  # activate among them
    plant.unanswered(np.zeros(2), seconds=0.3)
    # shutdown as `ros2 lifecycle set /smc_controller shutdown` sends it: id and label
    shut_down(life, Transition(id=T.TRANSITION_UNCONFIGURED_SHUTDOWN, label='shutdown'))
    ctl.wait(timeout=30)
    out = ros.stop(ctl)
    assert ctl.returncode == 0, out
    assert len(plant.commands) == 0, 'nothing was ever commanded'
    assert 'configure failed: target_positions has 1 values' in out, out
    assert 'Traceback' not in out, out


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))
