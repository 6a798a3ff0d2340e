"""config/hardware.yaml as a user of a real arm starts it: no sim time, lifecycle bring-up, the
URDF placeholder refused until replaced (real smc_controller process; the test plays the robot's
joint_state_broadcaster and effort controller)."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import yaml
from lifecycle_msgs.msg import Transition

from conftest import REPO
from test_lifecycle import Lifecycle, Plant, probe  # noqa: F401 -- probe: the fixture
from test_nodes import Params

HW = str(REPO / 'config' / 'hardware.yaml')
URDF = REPO / 'tvsl_control' / 'urdf' / 'scara_3dof.urdf'
CTL = 'tvsl_control.nodes.smc_controller'


def test_hardware_file_is_not_a_simulation_file():
    p = yaml.safe_load(open(HW))['smc_controller']['ros__parameters']
    assert p['use_sim_time'] is False and p['autostart'] is False
    assert p['stop_action'] == 'hold' and p['applied_effort'] == 'commands'
    assert 'REPLACE' in p['model'] and p['target_positions'] == []
    assert p['law'] == 'tvsl_discrete' and p['command_delay'] == 1  # README's recommendation


def test_hardware_file_brings_the_controller_up_by_lifecycle(ros, probe):
    life = Lifecycle(probe)
    params = Params(probe, 'smc_controller')
    plant = Plant(probe, names=('joint1', 'joint2', 'joint3'))  # the SCARA's joints
    probe.start()
    # as shipped: the URDF placeholder fails configure (nothing is commanded)
    ctl = ros.start(CTL, '--ros-args', '--params-file', HW)
    assert life.state() == 'unconfigured'
    assert not life.set(Transition.TRANSITION_CONFIGURE)
    out = ros.stop(ctl)
    assert 'configure failed: model:' in out, out
    # with a real URDF: configure, activate; at rest with target_positions empty the arm is
    # held where it is: the command is gravity alone, G = [0, 0, -m3 g] for this SCARA
    ctl = ros.start(CTL, '--ros-args', '--params-file', HW, '-p', f'model:={URDF}')
    assert params.client.wait_for_services(timeout_sec=20.0)
    assert params.value('use_sim_time') is False
    assert life.set(Transition.TRANSITION_CONFIGURE)
    plant.unanswered(np.zeros(3), seconds=0.3)
    assert life.set(Transition.TRANSITION_ACTIVATE)
    m3 = float(ET.parse(URDF).getroot().find("link[@name='link3']/inertial/mass")
               .get('value'))
    q = np.array([0.2, -0.3, 0.05])
    for _ in range(3):
        u = plant.ask(q, np.zeros(3))
        # 1e-9 N m: -m3 g through Pinocchio's RNEA is exact to rounding (~1e-15)
        np.testing.assert_allclose(u, [0.0, 0.0, -m3 * 9.81], rtol=0, atol=1e-9)
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    out = ros.stop(ctl)
    assert ctl.returncode == 0, out
    np.testing.assert_allclose(plant.commands[-1][1].data, [0.0, 0.0, -m3 * 9.81],
                               rtol=0, atol=1e-9)  # the hold: the same gravity torque
