"""Position limits as inelastic end stops, divergence and messages that name the joint (issue 25).

In-process: :class:`~tvsl_control.core.sim.end_stop.EndStops` puts a joint past a limit back on it
and zeroes only its velocity into the limit; :func:`~tvsl_control.core.sim.end_stop.divergence`
names the joints of a non-finite or absurd state. Through the node: a prismatic finger made in
the test, starting at its lower limit under gravity with no command on it, rests on its stop
(arm_sim ran on and exited 0, where it stopped with "position outside the limits" before);
an ``initial_positions`` outside a joint's limits is refused naming the joint.
"""
from __future__ import annotations

import math
import re

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from rclpy.qos import QoSProfile

from tvsl_control.core.sim.end_stop import ABSURD, EndStops, divergence
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.dynamics.model import ArmModel, joint_label

from test_nodes import SIM, by_stamp, finish, probe, wait_until  # noqa: F401 (probe: a fixture)

INF = math.inf


def test_end_stop_clamps_and_zeroes_only_the_velocity_into_the_limit():
    stops = EndStops([0.0, -1.0, -INF, 0.0], [1.0, 1.0, INF, 0.5])
    q = np.array([-1e-6, 1.2, 1e9, 0.7])
    dq = np.array([-0.1, 0.3, 5.0, -0.2])  # the last joint is past its upper limit, moving back
    q1, dq1, hit = stops.apply(q, dq)
    assert q1.tolist() == [0.0, 1.0, 1e9, 0.5]
    assert dq1.tolist() == [0.0, 0.0, 5.0, -0.2], 'only the velocity into the limit is zeroed'
    assert hit.tolist() == [0, 1, 3]
    assert q.tolist() == [-1e-6, 1.2, 1e9, 0.7], 'the arrays given are not written to'
    inside = np.array([0.0, 1.0, -3.0, 0.25])  # on a limit is inside
    same, same_dq, none = stops.apply(inside, dq)
    assert none is None and same is inside and same_dq is dq
    assert stops.side(0, 0.0) == 'lower' and stops.side(3, 0.5) == 'upper'
    free = EndStops([-INF, -INF], [INF, INF])
    assert free.apply(np.array([1e5, -1e5]), np.zeros(2))[2] is None


def test_divergence_names_the_joints():
    names = ('left_s0', 'left_s1', 'left_e0')
    assert divergence(names, np.zeros(3), np.ones(3)) is None
    msg = divergence(names, np.array([0.0, math.nan, 0.0]), np.array([0.0, 1.0, math.inf]),
                     np.array([1.0, 2.0, 3.0]), t=0.012)
    assert msg.startswith('non-finite state at t = 0.012000 s: left_s1 q = nan'), msg
    assert 'left_e0 q = 0, dq = inf, u = 3' in msg and 'left_s0' not in msg
    msg = divergence(names, np.array([0.0, 2 * ABSURD, 0.0]), np.zeros(3))
    assert msg == 'state beyond 1e+06 (rad, m, /s): left_s1 q = 2e+06, dq = 0', msg
    many = divergence([f'j{i}' for i in range(9)], np.full(9, math.nan), np.zeros(9))
    assert many.endswith('; and 3 more joints') and 'j5' in many and 'j6' not in many


def test_design_messages_name_the_joint():
    ur5 = load_model('example-robot-data/ur_description/urdf/ur5_robot.urdf')
    assert joint_label(ur5, 1) == 'shoulder_lift_joint'
    assert joint_label(object(), 1) == 'joint 2'


FINGER_URDF = """<?xml version="1.0"?>
<robot name="finger">
  <link name="base"/>
  <link name="carriage">
    <inertial><origin xyz="0 0 0"/><mass value="0.5"/>
      <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="finger">
    <inertial><origin xyz="0 0 0"/><mass value="0.03"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="carriage"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="50" velocity="1"/>
  </joint>
  <joint name="finger_joint" type="prismatic">
    <parent link="carriage"/><child link="finger"/><axis xyz="0.6 0 0.8"/>
    <limit lower="0" upper="0.02" effort="20" velocity="0.1"/>
  </joint>
</robot>
"""


def test_a_finger_at_its_limit_under_gravity_rests_on_its_end_stop(ros, probe, tmp_path):
    """The finger (a prismatic joint tilted up from the slide's axis, lower limit 0) starts at
    0 with no command on it: not in arm_sim's `joints`, held at 0 by the gripper hold. The
    slide is pushed along +x, and through the coupling of the two the finger is pushed back
    along its axis, below 0, as Baxter's were by its arm. arm_sim runs its 0.2 s and exits 0;
    every published finger position is within [0, 0.02] and the stop is logged by name."""
    urdf = tmp_path / 'finger.urdf'
    urdf.write_text(FINGER_URDF)
    model = ArmModel.from_urdf(urdf)
    assert model.joint_names == ('slide', 'finger_joint') and model.position_lower[1] == 0.0
    states = probe.collect(JointState, 'joint_states')
    pub = probe.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                      QoSProfile(depth=10))
    probe.start()
    sim = ros.start(SIM, '--ros-args', '-p', f'model:={urdf}', '-p', 'lockstep:=true',
                    '-p', 'joints:=[slide]', '-p', 'duration:=0.2')
    wait_until(lambda: states, 30.0, 'state 0')
    wait_until(lambda: pub.get_subscription_count() > 0, 10.0, 'arm_sim to subscribe')
    for _ in range(400):
        if sim.poll() is not None:
            break
        n = len(states)
        pub.publish(Float64MultiArray(data=[2.0]))
        wait_until(lambda: len(states) > n or sim.poll() is not None, 5.0, 'a step')
    rc, out = finish(ros, sim, timeout=10.0)
    print(out)
    assert rc == 0, out
    assert 'finger_joint reached its lower limit 0 m at t = 0.002000 s' in out, out
    m = re.search(r'steps ended on an end stop: finger_joint (\d+)', out)
    assert m and int(m.group(1)) >= 90, out  # it sags every step the hold lets it
    js = by_stamp(states)
    assert sorted(js) == [k * 2_000_000 for k in range(101)]
    finger = np.array([js[k].position[1] for k in sorted(js)])
    assert finger.min() == 0.0 and finger.max() < 1e-4, finger
    slide = np.array([js[k].position[0] for k in sorted(js)])
    assert slide[-1] > 0.05, 'the commanded joint moved on'


def test_initial_positions_outside_a_limit_is_refused_naming_the_joint(ros, tmp_path):
    urdf = tmp_path / 'finger.urdf'
    urdf.write_text(FINGER_URDF)
    sim = ros.start(SIM, '--ros-args', '-p', f'model:={urdf}', '-p', 'lockstep:=true',
                    '-p', 'initial_positions:=[0.0, 0.05]')
    rc, out = finish(ros, sim, timeout=30.0)
    print(out)
    assert rc == 2, out
    assert ('initial_positions[1] = 0.05 for finger_joint is outside its URDF position limits '
            '[0, 0.02]: it breaks the upper limit') in out, out
