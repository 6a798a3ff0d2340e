"""smc_controller as a managed node and its stop command, over DDS (the `ros` fixture).

The test process plays the plant (`Plant`: publishes joint_states, waits for each answer, as a
ros2_control loop would see it) and calls the lifecycle services as ``ros2 lifecycle set`` does.
The stop command is checked against paper 000's gravity vector of eq. (24) written out here
(l1 = 0.4 m, l2 = 0.3 m, m1 = m2 = 1 kg, point masses at the link ends, g = 9.81 m/s^2), not
against the package's own model code.
"""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.core.params.tables import build_law
from tvsl_control.core.sim.scenario import load_scenario

from test_nodes import PAPER000, Params, Probe, joint_state, wait_until

CTL = 'tvsl_control.nodes.smc_controller'
NAMES = ('joint1', 'joint2')
MS = 1_000_000


def paper000_gravity(q) -> np.ndarray:
    """G(q) of paper 000 eq. (24): [(m1 + m2) g l1 c1 + m2 g l2 c12, m2 g l2 c12] [N m]."""
    l1, l2, m1, m2, g = 0.4, 0.3, 1.0, 1.0, 9.81
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    return np.array([(m1 + m2) * g * l1 * c1 + m2 * g * l2 * c12, m2 * g * l2 * c12])


@pytest.fixture
def probe(ros):
    p = Probe()
    yield p
    p.close()


class Plant:
    """The test's fake plant: states on joint_states, the controller's commands collected."""

    def __init__(self, probe, names=NAMES):
        self.commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
        self.pub = probe.node.create_publisher(JointState, 'joint_states', QoSProfile(depth=10))
        self.names = tuple(names)
        self.k = 0

    def state(self, q, dq=None):
        dq = np.zeros(len(self.names)) if dq is None else dq
        msg = joint_state(self.k * 2 * MS, self.names, q, dq)
        self.k += 1
        return msg

    def ask(self, q, dq=None, timeout=30.0) -> np.ndarray:
        """Publish the next state (re-sent every 0.2 s, as arm_sim does) until it is answered."""
        return self.ask_msg(self.state(q, dq), timeout)

    def ask_msg(self, msg, timeout=30.0) -> np.ndarray:
        n = len(self.commands)
        deadline = time.monotonic() + timeout
        while len(self.commands) == n:
            self.pub.publish(msg)
            until = time.monotonic() + 0.2
            while len(self.commands) == n and time.monotonic() < until:
                time.sleep(0.001)
            assert time.monotonic() < deadline, 'the controller never answered'
        return np.array(self.commands[n][1].data)

    def unanswered(self, q, seconds=0.5) -> None:
        """States for `seconds` (stamps advancing): no command may come."""
        n = len(self.commands)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pub.publish(self.state(q))
            time.sleep(0.01)
        assert len(self.commands) == n, [list(c[1].data) for c in self.commands[n:]]


def start_controller(ros, *args):
    # wall time (the fake plant publishes no clock); no state timeout during the test
    return ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'use_sim_time:=false',
                     '-p', 'state_timeout:=1000000', *args)


def drive(plant, steps=5):
    """A few answered states of paper 000's start, moving; the last position."""
    q = np.array([3.9269908169872414, 1.4959965017094252])
    for k in range(steps):
        plant.ask(q + 0.001 * k)
    return q + 0.001 * (steps - 1)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_publishes_the_hold_torque_before_exit(ros, probe, sig):
    plant = Plant(probe)
    probe.start()
    ctl = start_controller(ros)
    q = drive(plant)
    n = len(plant.commands)
    ctl.send_signal(sig)
    out = ros.stop(ctl, sig=sig)
    print(out)
    assert ctl.returncode == 0, out
    # the stop was acknowledged before the node went away: it is here once the process ended
    assert len(plant.commands) == n + 1, 'one stop command after the last answer'
    u = np.array(plant.commands[-1][1].data)
    # the law's first answers at this state are far from gravity alone (it drives e(0) = pi)
    assert np.abs(np.array(plant.commands[-2][1].data) - paper000_gravity(q)).max() > 0.1
    # 1e-9 N m: the same closed form in another summation order (double rounding ~1e-15)
    np.testing.assert_allclose(u, paper000_gravity(q), rtol=0, atol=1e-9)
    assert 'shutdown: published the hold torque' in out


def test_the_hold_is_the_nominal_models_gravity_not_the_arms(ros, probe):
    """docs: 'hold: G^(q) of the nominal model at the last measured position'. With the
    controller's gravity 10 % off (model_scale.gravity 0.9, paper 001's error) the stop command
    is 0.9 G(q), not the arm's G(q) (their difference here is ~0.5-3 N m, far above the 1e-9
    of the comparison). Fails on a hold taken from the true model."""
    plant = Plant(probe)
    probe.start()
    ctl = start_controller(ros, '-p', 'model_scale.gravity:=0.9')
    q = drive(plant)
    out = ros.stop(ctl, sig=signal.SIGTERM)
    assert ctl.returncode == 0, out
    u = np.array(plant.commands[-1][1].data)
    g = paper000_gravity(q)
    assert np.abs(g - 0.9 * g).min() > 0.1
    np.testing.assert_allclose(u, 0.9 * g, rtol=0, atol=1e-9)
    assert 'shutdown: published the hold torque' in out


def test_stop_action_zero_and_hold_within_effort_limits(ros, probe):
    plant = Plant(probe)
    probe.start()
    ctl = start_controller(ros, '-p', 'stop_action:=zero')
    drive(plant)
    ros.stop(ctl, sig=signal.SIGTERM)
    assert list(plant.commands[-1][1].data) == [0.0, 0.0]
    # hold within effort_limits: joint 1's gravity torque (~3 N m at this q) clipped at 1 N m
    n = len(plant.commands)
    ctl = start_controller(ros, '-p', 'effort_limits:=[1.0, 5.0]')
    plant.k += 1000  # the new controller's first motion; stamps stay increasing anyway
    q = drive(plant)
    ros.stop(ctl, sig=signal.SIGINT)
    g = paper000_gravity(q)
    assert abs(g[0]) > 1.0 and abs(g[1]) < 5.0, g
    assert len(plant.commands) > n
    np.testing.assert_allclose(plant.commands[-1][1].data, [math.copysign(1.0, g[0]), g[1]],
                               rtol=0, atol=1e-9)


def test_exception_in_the_node_publishes_the_stop_command(ros, probe):
    """A Python exception out of a callback. No input makes the node raise (bad states are
    dropped, the law's numeric errors replaced), so the fault is injected: the law's step
    raises RuntimeError from the 4th state on -- the only stand-in in this file."""
    plant = Plant(probe)
    probe.start()
    code = ('import sys; from tvsl_control.core.control import tvsl; orig = tvsl.TvslLaw.step\n'
            'def step(self, t, *a, **k):\n'
            '    if t > 0.005: raise RuntimeError("injected fault")\n'
            '    return orig(self, t, *a, **k)\n'
            'tvsl.TvslLaw.step = step\n'
            'from tvsl_control.nodes.smc_controller import main; sys.exit(main())')
    ctl = subprocess.Popen([sys.executable, '-c', code, '--ros-args', '--params-file', PAPER000,
                            '-p', 'use_sim_time:=false'], env=ros.env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    ros.procs.append(ctl)
    q = drive(plant, steps=3)  # t = 0, 2, 4 ms: answered by the law
    n = len(plant.commands)
    plant.pub.publish(plant.state(q))  # t = 6 ms: the law raises
    ctl.wait(timeout=30)
    out = ros.stop(ctl)
    print(out)
    assert ctl.returncode != 0 and 'injected fault' in out
    assert len(plant.commands) == n + 1
    np.testing.assert_allclose(plant.commands[-1][1].data, paper000_gravity(q), rtol=0,
                               atol=1e-9)


class Lifecycle:
    """What `ros2 lifecycle set|get /smc_controller ...` call."""

    def __init__(self, probe, node='smc_controller'):
        self.change = probe.node.create_client(ChangeState, f'/{node}/change_state')
        self.get_state = probe.node.create_client(GetState, f'/{node}/get_state')

    # where a transition that succeeded leaves the node
    GOAL = {Transition.TRANSITION_CONFIGURE: 'inactive', Transition.TRANSITION_ACTIVATE: 'active',
            Transition.TRANSITION_DEACTIVATE: 'inactive',
            Transition.TRANSITION_CLEANUP: 'unconfigured'}

    def _call(self, client, request, timeout: float = 10.0):
        """The answer, or None when none came within `timeout`: a service sends its answer
        once, and drops it when the client's reply reader is not matched yet ('failed to send
        response (timeout)' in the node's log, seen on a fresh clone's run)."""
        assert client.wait_for_service(timeout_sec=20.0), client.srv_name
        fut = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        return fut.result() if fut.done() else None

    def state(self, tries: int = 3) -> str:
        """get_state changes nothing, so a lost answer is asked for again."""
        for _ in range(tries):
            got = self._call(self.get_state, GetState.Request(), timeout=5.0)
            if got is not None:
                return got.current_state.label
        raise AssertionError(f'no answer from {self.get_state.srv_name} in {tries} tries')

    def set(self, transition_id: int) -> bool:
        """A transition is not sent twice (a second configure would be refused): when its answer
        is lost, the state says whether it took place."""
        got = self._call(self.change, ChangeState.Request(transition=Transition(id=transition_id)))
        if got is not None:
            return got.success
        return self.state() == self.GOAL[transition_id]


def test_autostart_false_waits_for_activate_and_deactivate_stops(ros, probe):
    sc = load_scenario(PAPER000)
    plant = Plant(probe)
    life = Lifecycle(probe)
    params = Params(probe, 'smc_controller')
    probe.start()
    ctl = start_controller(ros, '-p', 'autostart:=false')
    assert life.state() == 'unconfigured'
    q0 = np.array([3.9269908169872414, 1.4959965017094252])
    plant.unanswered(q0)
    assert life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'inactive'
    plant.unanswered(q0)
    # a parameter set while inactive is taken into use by the motion that activation starts
    assert params.client.wait_for_services(timeout_sec=10.0)
    assert params.set('tvsl.gamma', [0.1, 0.2]).successful
    assert life.set(Transition.TRANSITION_ACTIVATE)
    assert life.state() == 'active'
    # the motion starts at the first state after activation: t = 0 of a law started there
    q1 = q0 + np.array([0.01, -0.02])
    law = build_law({**sc.controller, 'tvsl.gamma': [0.1, 0.2]})
    law.start(0.0, q1, np.zeros(2))
    want = law.step(0.0, q1, np.zeros(2)).u
    np.testing.assert_allclose(plant.ask(q1), want, rtol=1e-12, atol=1e-12)
    q = q1 + 0.001
    n = len(plant.commands)
    last = plant.ask(q)
    assert len(plant.commands) == n + 1 and np.isfinite(last).all()
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    assert life.state() == 'inactive'
    # deactivate: the stop command (hold at the last measured q), then nothing
    wait_until(lambda: len(plant.commands) == n + 2, 5.0, 'the stop command')
    np.testing.assert_allclose(plant.commands[-1][1].data, paper000_gravity(q), rtol=0,
                               atol=1e-9)
    plant.unanswered(q)
    # reactivated: a new motion from the state that comes next
    assert life.set(Transition.TRANSITION_ACTIVATE)
    q2 = q + 0.05
    law.start(0.0, q2, np.zeros(2))
    np.testing.assert_allclose(plant.ask(q2), law.step(0.0, q2, np.zeros(2)).u, rtol=1e-12,
                               atol=1e-12)
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    assert life.set(Transition.TRANSITION_CLEANUP)
    assert life.state() == 'unconfigured'
    n = len(plant.commands)
    out = ros.stop(ctl)  # nothing was commanded since the stop: nothing more on exit
    assert ctl.returncode == 0, out
    assert len(plant.commands) == n
    assert 'motions' in out and ', 2 motions' in out, out


def test_autostart_false_with_a_bad_model_fails_configure_and_stays(ros, probe):
    life = Lifecycle(probe)
    probe.start()
    ctl = start_controller(ros, '-p', 'autostart:=false', '-p', 'target_positions:=[1.0]')
    assert life.state() == 'unconfigured'
    assert not life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'unconfigured'
    out = ros.stop(ctl)
    assert 'configure failed: target_positions has 1 values' in out, out
    # with autostart the same error is a start-up error: one line, exit 2
    ctl = start_controller(ros, '-p', 'target_positions:=[1.0]')
    ctl.wait(timeout=30)
    out = ros.stop(ctl)
    assert ctl.returncode == 2 and 'target_positions has 1 values' in out, out
    assert 'Traceback' not in out


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))


@pytest.mark.parametrize('mode', ['state', 'commands'])
def test_applied_effort_state_or_the_laws_own_record(ros, probe, mode):
    """tvsl_discrete's observer takes the applied torque: joint_states.effort ('state', as
    arm_sim publishes the torque it held) or the law's own last command ('commands', for a
    robot whose effort is measured: here a measured torque 2 N m off what was sent)."""
    sc = load_scenario(PAPER000)
    plant = Plant(probe)
    probe.start()
    ctl = start_controller(ros, '-p', 'law:=tvsl_discrete', '-p', f'applied_effort:={mode}')
    law = build_law({**sc.controller, 'law': 'tvsl_discrete'})
    other = build_law({**sc.controller, 'law': 'tvsl_discrete'})  # the other mode, in step
    q = np.array([3.9269908169872414, 1.4959965017094252])
    dq = np.zeros(2)
    u_prev = None
    apart = 0.0
    for k in range(12):
        measured = None if u_prev is None else u_prev + 2.0
        msg = plant.state(q, dq)
        if measured is not None:
            msg.effort = [float(x) for x in measured]
        if k == 0:
            law.start(0.0, q, dq)
            other.start(0.0, q, dq)
        mine, theirs = (measured, None) if mode == 'state' else (None, measured)
        want = law.step(k * 2e-3, q, dq, mine).u
        apart = max(apart, np.abs(other.step(k * 2e-3, q, dq, theirs).u - want).max())
        u = plant.ask_msg(msg)
        np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
        u_prev = u
        q = q + 2e-3 * dq
        dq = dq + 2e-3 * np.array([-1.0, 0.5])
    assert apart > 1e-3, 'the two modes must differ here, or the test shows nothing'
    out = ros.stop(ctl)
    assert ctl.returncode == 0, out


def test_stop_action_set_live_is_the_next_stop(ros, probe):
    """`ros2 param set /smc_controller stop_action zero`, then Ctrl-C before any other state:
    the stop is the one just set (not the one of the running law's parameters)."""
    plant = Plant(probe)
    params = Params(probe, 'smc_controller')
    probe.start()
    ctl = start_controller(ros)
    drive(plant)
    assert params.client.wait_for_services(timeout_sec=20.0)
    r = params.set('stop_action', 'brake')
    assert not r.successful and 'must be one of: zero, hold' in r.reason, r.reason
    assert params.set('stop_action', 'zero').successful
    ros.stop(ctl, sig=signal.SIGINT)
    assert list(plant.commands[-1][1].data) == [0.0, 0.0]
