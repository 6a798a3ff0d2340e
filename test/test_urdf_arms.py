"""Real arms from example-robot-data (issue 12): URDFs nobody here wrote, through the package.

* D, C, G of the package's model equal Pinocchio's own on the raw URDF at random states, with
  continuous joints compared in the tangent space (the raw model at
  ``pin.integrate(raw, neutral, q)``, core/dynamics/urdf_arm.py), and through the controller's
  `JointView` (another order, a subset with the others locked) equal the raw model's rows.
* URDF limits by default (effort, velocity; the velocity binding in-process), a target outside
  the position limits refused.
* Seven arms through both nodes in lockstep (UR5; Panda with its two fingers held by arm_sim
  and locked by the controller; Kinova with three continuous joints, one starting a turn away,
  one crossing pi, published unwrapped, and with 5 of 6; Z1 with its gripper held; TIAGo;
  Baxter's left arm): the discrete TVSL keeps ITAE within the user guide's 2e-4 of eq. (12) per
  joint (eq. (12) designed here from the raw URDF's velocity limits), the held joints within
  the guide's 0.4 mm / 1.4 mrad, and the torque within the URDF's limits on every step.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pinocchio as pin
import pytest
import yaml
from std_msgs.msg import Float64MultiArray

from tools import readme_tables
from tvsl_control.core.design import tvsl_lines as design
from tvsl_control.core.sim import metrics
from tvsl_control.core.dynamics.load import load_model
from tvsl_control.core.dynamics.model import ModelScale
from tvsl_control.core.params.tables import ParameterError, build_law, build_plant, controller_model
from tvsl_control.core.dynamics.joint_view import LOCK_TOLERANCE, JointView
from tvsl_control.core.dynamics.urdf_arm import configuration, example_robot_data_path, wrap_near

from test_nodes import (Params, Probe, by_stamp, designs_logged, finish, stamp_ns,
                        start_lockstep_pair, wait_until)

ERD = 'example-robot-data/'
URDFS = {
    'ur5': 'ur_description/urdf/ur5_robot.urdf',
    'panda': 'panda_description/urdf/panda.urdf',
    'kinova': 'kinova_description/robots/kinova.urdf',
    'z1': 'z1_description/urdf/z1.urdf',
    'so101': 'so_arm_description/urdf/so101.urdf',
    'xarm7': 'xarm_description/urdf/xarm7.urdf',
    'kinova5': 'kinova_description/robots/kinova.urdf',
    'tiago': 'tiago_description/robots/tiago.urdf',
    'baxter': 'baxter_description/urdf/baxter.urdf',
}
T = 0.002


def printed(sentence: str, rounded: bool = False) -> float:
    """The number at NUM in `sentence` as the docs print it (whitespace flattened); with
    `rounded`, half a unit of its last printed digit above it (0.4 -> 0.45): the bound the
    printed, rounded figure states."""
    words = ' '.join(readme_tables.docs_text().split())
    pattern = re.escape(sentence).replace('NUM', r'([0-9.]+(?:e-?[0-9]+)?)')
    found = re.findall(pattern, words)
    assert len(found) == 1, (sentence, found)
    value = float(found[0])
    if rounded:
        digits = len(found[0].split('.')[1]) if '.' in found[0] else 0
        value += 0.5 * 10.0 ** -digits
    return value


def raw_and_model(name):
    path = example_robot_data_path(URDFS[name])
    raw = pin.buildModelFromUrdf(path)
    return raw, load_model(ERD + URDFS[name])


def random_state(model, rng):
    lo = np.where(np.isfinite(model.position_lower), model.position_lower, -math.pi)
    hi = np.where(np.isfinite(model.position_upper), model.position_upper, math.pi)
    return rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, model.n)


def raw_dynamics(raw, data, q, dq):
    """D, C, G of the raw URDF model at the angles q (Pinocchio's own calls)."""
    qc = configuration(raw, q)
    M = pin.crba(raw, data, qc)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    return (M, pin.computeCoriolisMatrix(raw, data, qc, dq),
            pin.computeGeneralizedGravity(raw, data, qc))


# ------------------------------------------------------------------ dynamics against Pinocchio
@pytest.mark.parametrize('name', sorted(set(URDFS) - {'kinova5'}))
def test_dynamics_equal_pinocchio_on_the_raw_urdf(name):
    raw, model = raw_and_model(name)
    assert model.n == raw.nv and model.joint_names == tuple(raw.names[1:])
    if name == 'kinova':
        assert raw.nq == 9 and model.continuous.tolist() == [True, False, False, True, False, True]
    elif name == 'tiago':
        assert raw.nq == 50 and np.flatnonzero(model.continuous).tolist() == [46, 47]
    else:
        assert not model.continuous.any()
    assert np.all(np.isinf(model.position_lower[model.continuous]))
    np.testing.assert_array_equal(model.effort_limits, raw.effortLimit)
    np.testing.assert_array_equal(model.velocity_limits, raw.velocityLimit)
    rng = np.random.default_rng(12)
    data = raw.createData()
    for _ in range(20):
        q, dq = random_state(model, rng)
        if model.continuous.any():
            q[model.continuous] += rng.integers(-3, 4, model.continuous.sum()) * 2 * math.pi
        D, C, G = raw_dynamics(raw, data, q, dq)
        # the same Pinocchio algorithms on models whose joints agree to the last bit for
        # bounded joints; a continuous joint's (cos, sin) from pin.integrate vs the revolute
        # joint's own cos/sin of the angle: rounding of one ulp, relative 1e-12 is generous
        np.testing.assert_allclose(model.inertia(q), D, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(model.coriolis(q, dq), C, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(model.gravity(q), G, rtol=1e-12, atol=1e-11)


def test_view_in_another_order_with_locked_fingers_equals_the_raw_rows():
    raw, model = raw_and_model('panda')
    joints = [f'panda_joint{i}' for i in (7, 3, 1, 2, 6, 5, 4)]
    view = controller_model({'model': ERD + URDFS['panda'], 'joints': joints})
    assert isinstance(view, JointView) and view.joint_names == tuple(joints)
    assert view.locked_names == ('panda_finger_joint1', 'panda_finger_joint2')
    idx = [model.joint_names.index(j) for j in joints]
    np.testing.assert_array_equal(view.effort_limits, model.effort_limits[idx])
    rng = np.random.default_rng(3)
    data = raw.createData()
    for _ in range(10):
        q, dq = random_state(model, rng)
        dq[7:] = 0.0  # locked joints do not move
        view.lock(q[7:])
        D, C, G = raw_dynamics(raw, data, q, dq)
        ix = np.ix_(idx, idx)
        M, b = view.inertia_and_bias(q[idx], dq[idx])
        np.testing.assert_allclose(M, D[ix], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(view.coriolis(q[idx], dq[idx]), C[ix], rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(view.gravity(q[idx]), G[idx], rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(b, (C @ dq + G)[idx], rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize('locked', [(5,), (0,), (0, 3, 5), (2,)])
def test_continuous_joints_locked_or_controlled_in_a_subset_equal_the_raw_rows(locked):
    """Issue 25: Kinova (continuous joints 1, 4, 6) with a `joints` subset. The angle model
    carries the URDF's frames (without them pin.buildReducedModel segfaulted), and the reduced
    model equals the raw URDF model's rows at pin.integrate's (cos, sin) configuration, with a
    locked continuous joint any number of turns away."""
    raw, model = raw_and_model('kinova')
    assert [f.name for f in model.pin_model.frames] == [f.name for f in raw.frames]
    assert [f.parentJoint for f in model.pin_model.frames] == [f.parentJoint for f in raw.frames]
    active = [i for i in range(6) if i not in locked]
    view = controller_model({'model': ERD + URDFS['kinova'],
                             'joints': [model.joint_names[i] for i in active]})
    assert view.locked_names == tuple(model.joint_names[i] for i in locked)
    rng = np.random.default_rng(25)
    data = raw.createData()
    for _ in range(8):
        q, dq = random_state(model, rng)
        q[model.continuous] += rng.integers(-3, 4, 3) * 2 * math.pi
        dq[list(locked)] = 0.0
        view.lock(q[list(locked)])
        D, C, G = raw_dynamics(raw, data, q, dq)
        M, b = view.inertia_and_bias(q[active], dq[active])
        np.testing.assert_allclose(M, D[np.ix_(active, active)], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(view.gravity(q[active]), G[active], rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(b, (C @ dq + G)[active], rtol=1e-12, atol=1e-10)
    # and the law builds on it (the crash: build_law -> lock -> buildReducedModel)
    law = build_law({'model': ERD + URDFS['kinova'], 'law': 'tvsl_discrete',
                     'joints': [model.joint_names[i] for i in active],
                     'target_positions': [[0.3, 2.0, 1.5, 0.3, 2.0, 0.3][i] for i in active]},
                    q_start=np.array([[0.0, 2.3, 1.8, 0.0, 2.3, 0.0][i] for i in active]))
    assert law.model.joint_names == tuple(model.joint_names[i] for i in active)


def test_tiago_raw_urdf_with_its_arm_as_joints_builds_in_both_nodes_models():
    """TIAGo's raw URDF: two continuous wheel joints among 48, the arm's seven as `joints`."""
    spec = ERD + 'tiago_description/robots/tiago.urdf'
    arm = [f'arm_{i}_joint' for i in range(1, 8)]
    plant = build_plant({'model': spec, 'joints': arm})
    m = plant.model
    assert m.n == 48 and m.continuous.sum() == 2
    assert [m.joint_names[i] for i in plant.commanded] == arm
    view = controller_model({'model': spec, 'joints': arm})
    assert len(view.locked_names) == 41 and 'wheel_left_joint' in view.locked_names
    law = build_law({'model': spec, 'law': 'tvsl_discrete', 'joints': arm,
                     'target_positions': [0.5, 0.2, -1.2, 1.0, 0.3, -0.3, 0.3]},
                    q_start=np.full(7, 0.2))
    assert law.model.n == 7


def test_locked_joints_rebuild_only_beyond_the_tolerance():
    view = JointView(load_model(ERD + URDFS['z1']), ModelScale(), [f'joint{i}' for i in range(1, 7)])
    assert view.locked_names == ('jointGripper',)
    builds = view.builds
    assert view.lock([-0.5]) and view.builds == builds + 1
    assert not view.lock([-0.5 + 0.9 * LOCK_TOLERANCE]), 'within the tolerance: kept'
    assert view.lock([-0.5 + 1.1 * LOCK_TOLERANCE])
    np.testing.assert_allclose(view.locked_positions, [-0.5 + 1.1 * LOCK_TOLERANCE])
    with pytest.raises(ValueError, match=r"\['gripper'\] not joints of z1"):
        JointView(view.full, ModelScale(), ['joint1', 'gripper'])
    with pytest.raises(ParameterError, match='duplicate'):
        build_plant({'model': ERD + URDFS['z1'], 'joints': ['joint1', 'joint1']})


def test_continuous_error_is_taken_the_short_way_round():
    mask = np.array([True, False])
    # 0.2 + 4 pi against 3.0: two turns off, and 0.2 - 3.0 = -2.8 is already the short way
    q = wrap_near([0.2 + 4 * math.pi, 0.2 + 4 * math.pi], [3.0, 3.0], mask)
    assert q[0] == pytest.approx(0.2, abs=1e-12) and q[1] == 0.2 + 4 * math.pi
    # 0.2 against 6.0: the short way is +2 pi - 5.8 = 0.483 rad, not -5.8
    assert wrap_near([0.2], [6.0], np.array([True]))[0] - 6.0 == pytest.approx(0.2 + 2 * math.pi
                                                                                - 6.0)
    # the boundary: [-pi, pi)
    assert wrap_near([math.pi], [0.0], np.array([True]))[0] == pytest.approx(-math.pi)


def test_urdf_limits_by_default():
    spec = ERD + URDFS['panda']
    plant = build_plant({'model': spec, 'joints': [f'panda_joint{i}' for i in range(1, 8)]})
    np.testing.assert_array_equal(plant.effort_limits, [87, 87, 87, 87, 12, 12, 12, 100, 100])
    assert plant.commanded == tuple(range(7))
    ctl = {'model': spec, 'law': 'tvsl_discrete', 'joints': [f'panda_joint{i}' for i in range(1, 8)],
           'tvsl.v_max': [], 'target_positions': [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0]}
    law = build_law(ctl, q_start=np.zeros(7))
    np.testing.assert_array_equal(law.v_max, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(law.saturate.limits, [87, 87, 87, 87, 12, 12, 12])
    law.start(0.0, np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 1.0]), np.zeros(7))
    out = law.step(0.0, np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 1.0]), np.full(7, 50.0))
    assert out.saturated.any() and np.all(np.abs(out.u) <= law.saturate.limits)
    with pytest.raises(ParameterError, match=r'target_positions\[3\] = -3.5 for panda_joint4 is '
                                             r'outside its URDF position limits \[-3.0718, '
                                             r'-0.0698\]: it breaks the lower limit -3.0718'):
        build_law({**ctl, 'target_positions': [0.0, 0.0, 0.0, -3.5, 0.0, 1.5, 0.0]})
    with pytest.raises(ParameterError, match='upper limit'):
        build_law({**ctl, 'target_positions': [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 3.0]})
    # a continuous joint has no position limit: any angle is a target
    build_law({'model': ERD + URDFS['kinova'], 'target_positions': [9.0, 2, 1.5, -9, 2, 9]})


def test_an_empty_v_max_is_the_urdf_velocity_limit_where_it_binds():
    """`tvsl.v_max: []` (config/panda_tvsl.yaml's) is the URDF's <limit velocity> per joint in
    `joints` order, where it binds: the user guide's in-process case, Panda with `joints`
    reversed, joints 1 and 7 far from their targets at a_max = 8 rad/s^2, so their lines take
    the velocity branch of section 3 and |dq| runs at the URDF's limit (Pinocchio's own parse:
    2.175 and 2.61 rad/s) to the guide's printed relative tolerance, no joint above its limit.
    Mutations that fail it: core/params/tables.py `_v_max` returning the default [2.0], the
    first joint's limit for all, or the limits in the URDF's order instead of `joints`'."""
    from tvsl_control.core.sim.scenario import load_scenario
    rel = printed('peaks at the URDF\'s limit, within NUM of it (relative)')
    a_max = printed('targets 2.5 and 2.8 rad away and a_max = NUM rad/s^2')
    sc = load_scenario('panda')
    assert sc.controller['tvsl.v_max'] == []  # the params file's `v_max: []`
    names = sc.controller['joints']
    order = names[::-1]
    target = dict(zip(names, [2.0, -0.3, 0.0, -1.7, 0.0, 1.7, -2.4]))
    sc = sc.with_overrides(plant={'joints': order},  # the command's data[i] is joints[i]'s
                           controller={'joints': order, 'target_positions':
                                       [target[j] for j in order], 'tvsl.a_max': [a_max]})
    q0 = dict(zip(names, sc.plant['initial_positions']))
    assert (q0['panda_joint1'] - target['panda_joint1'],
            q0['panda_joint7'] - target['panda_joint7']) == pytest.approx((-2.5, 2.8))
    raw = pin.buildModelFromUrdf(example_robot_data_path(URDFS['panda']))
    v_urdf = np.array([raw.velocityLimit[raw.joints[raw.getJointId(j)].idx_v] for j in order])
    assert len(set(v_urdf)) == 2  # 2.175 on joints 1-4, 2.61 on 5-7
    r = sc.simulate(duration=0.8)  # on the plateau from ~0.3 s
    law = build_law(sc.controller, q_start=np.array([q0[j] for j in order]))
    np.testing.assert_array_equal(law.v_max, v_urdf)
    far = [order.index('panda_joint1'), order.index('panda_joint7')]
    designs = design.design_lines([q0[j] - target[j] for j in order], v_urdf, a_max,
                                  sc.controller['tvsl.c_f'])
    assert [designs[i].branch[0] for i in far] == ['v', 'v'], designs
    assert all(designs[i].branch == 'a' for i in range(7) if i not in far)
    peak = np.abs(r.dq).max(axis=0) / v_urdf
    print(f'max |dq| / URDF velocity limit, joints {order}: {np.round(peak, 7).tolist()}')
    assert np.all(np.abs(peak[far] - 1) <= rel), peak
    assert np.all(peak <= 1 + rel), peak


# ------------------------------------------------------------------ four arms through the nodes
# (model, controlled joints or [] for all, q(0) of every URDF joint, target of the controlled)
ARMS = {
    'ur5': ([], [0.0, -1.2, 1.0, -1.0, 0.5, 0.0], [0.3, -0.9, 0.7, -1.3, 0.8, 0.3]),
    'panda': ([f'panda_joint{i}' for i in range(1, 8)],
              [0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7, 0.02, 0.02],
              [0.3, -0.2, 0.3, -1.7, 0.3, 1.8, 1.0]),
    # joint 1 starts a turn away: 0.2 + 2 pi; the short way to 0.5 is +0.3 rad, not -5.98;
    # joint 6 (continuous too) crosses pi on its way from pi - 0.15 to pi + 0.15
    'kinova': ([], [0.2 + 2 * math.pi, 2.0, 1.5, 0.0, 2.0, math.pi - 0.15],
               [0.5, 2.3, 1.8, 0.3, 2.3, math.pi + 0.15]),
    'z1': ([f'joint{i}' for i in range(1, 7)], [0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -0.5],
           [0.3, 1.3, -1.3, 0.3, 0.3, 0.3]),
    # issue 25: continuous joints with a subset (SIGSEGV in smc_controller before): Kinova's
    # last continuous joint held by arm_sim and locked by the controller
    'kinova5': ([f'j2s6s200_joint_{i}' for i in range(1, 6)],
                [0.2 + 2 * math.pi, 2.0, 1.5, 0.0, 2.0, 0.0], [0.5, 2.3, 1.8, -0.3, 2.3]),
    # TIAGo's raw URDF (48 joints, two continuous wheels) with its arm as joints; the torso and
    # most finger joints start at their lower limit 0 and rest there on the end stop
    'tiago': ([f'arm_{i}_joint' for i in range(1, 8)],
              [0.0, 0.2, 0.0, -1.5, 1.0] + [0.0] * 43,
              [0.5, -0.3, -1.2, 1.3, 0.3, -0.3, 0.3]),
    # Baxter's left arm; its fingers start at 0, their URDF limit (arm_sim stopped with
    # "position outside the limits" on a 1-2 um sag before). Both shoulders bent: at q = 0
    # gravity on s1 (56 N m) is beyond its 50 N m limit, and the held right arm would fall
    'baxter': (['left_s0', 'left_s1', 'left_e0', 'left_e1', 'left_w0', 'left_w1', 'left_w2'],
               [0.0] + [0.0, -0.8, 0.0, 1.8, 0.0, 0.5, 0.0, 0.0, 0.0] * 2,
               [0.3, -1.1, 0.3, 2.1, -0.3, 0.8, 0.3]),
}


def _first_contacts_named_once_per_step(sim_out: str) -> None:
    """Every joint the exit summary counts on an end stop was named at its first contact, in
    one log line per step however many joints met a stop in it (TIAGo's hand: 17 at once)."""
    m = re.search(r'steps ended on an end stop: (.*?);', sim_out)
    counted = {} if m is None else dict(re.findall(r'(\S+) (\d+)', m.group(1)))
    one = re.findall(r'\]: (\S+) reached its (?:lower|upper) limit \S+ (?:rad|m) '
                     r'at t = ([\d.]+) s', sim_out)
    many = re.findall(r'(\d+) joints reached an end stop at t = ([\d.]+) s \([^)]*\): (.*)',
                      sim_out)
    named = [j for j, _ in one]
    for n, _, listed in many:
        joints = re.findall(r'(\S+) its (?:lower|upper) limit', listed)
        assert len(joints) == int(n), listed
        named += joints
    times = [t for _, t in one] + [t for _, t, _ in many]
    assert sorted(named) == sorted(counted), (named, counted)
    assert len(times) == len(set(times)), 'one line per step'


@pytest.mark.parametrize('name', sorted(ARMS))
def test_arm_through_the_nodes_keeps_eq12_within_its_limits(ros, tmp_path, name):
    joints, q0, target = ARMS[name]
    spec = ERD + URDFS[name]
    duration = 1.2  # t_f = 0.9 s: the lines rotate, then 0.3 s on the final slope
    common = {'model': spec, 'sample_time': T}
    # a_max = 1 rad/s^2 and c_f = 3 1/s with v_max from the URDF: the peak torques are 1-28 % of
    # the URDF's limits (in-process), so they do not bind (binding torque: the design's job)
    ctl = {**common, 'use_sim_time': True, 'law': 'tvsl_discrete', 'target_positions': target,
           'tvsl': {'v_max': [], 'a_max': [1.0], 'c_f': [3.0]}}
    sim = {**common, 'initial_positions': q0, 'lockstep': True, 'publish_clock': True,
           'duration': duration}
    if joints:
        ctl['joints'], sim['joints'] = list(joints), list(joints)  # no YAML alias: rcl refuses
    params = tmp_path / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'arm_sim': {'ros__parameters': sim},
                                      'smc_controller': {'ros__parameters': ctl}}))
    probe = Probe()
    try:
        commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
        states, refs, _, launch = start_lockstep_pair(ros, probe, params=str(params))
        client = Params(probe, 'smc_controller')
        probe.start()
        sim_proc, ctl_proc = launch()
        rc, sim_out = finish(ros, sim_proc)
        N = int(round(duration / T))
        if rc == 0:
            wait_until(lambda: refs and stamp_ns(refs[-1][1]) >= N * 2_000_000, 30.0,
                       'the reference of the last state')
            # a target outside the URDF's position limits is refused through the service
            if name == 'panda':
                bad = list(target)
                bad[3] = -3.5
                r = client.set('target_positions', bad)
                assert not r.successful and 'panda_joint4 is outside its URDF position limits' \
                    in r.reason and 'lower limit -3.0718' in r.reason, r.reason
                assert client.value('target_positions') == target
        ctl_out = ros.stop(ctl_proc)
    finally:
        probe.close()
    print(sim_out, ctl_out, sep='\n')
    assert rc == 0, sim_out
    _first_contacts_named_once_per_step(sim_out)
    model = load_model(spec)
    ctl_names = joints or list(model.joint_names)
    idx = [model.joint_names.index(j) for j in ctl_names]
    js = by_stamp(states)
    stamps = sorted(js)
    assert stamps == [k * 2_000_000 for k in range(N + 1)]
    assert list(js[0].name) == list(model.joint_names), 'arm_sim publishes the whole URDF'
    t = np.array(stamps) * 1e-9
    q_all = np.array([js[s].position for s in stamps])
    cont = np.flatnonzero(model.continuous)
    if cont.size:
        # the user guide: arm_sim publishes a continuous joint's angle unwrapped. State 0 is
        # q(0) as given (Kinova's joint 1 a turn away: 0.2 + 2 pi, not 0.2), no step jumps by a
        # turn (the motion moves < 2 mrad a step), joint 6 passes pi without wrapping to -pi,
        # and each controlled one ends near its target (0.03 rad left on the final slope at
        # 1.2 s) as many turns away as it started
        np.testing.assert_array_equal(q_all[0, cont], np.asarray(q0)[cont])
        assert np.abs(np.diff(q_all[:, cont], axis=0)).max() < 0.01
        if name == 'kinova':
            assert q_all[:, 5].min() < math.pi < q_all[:, 5].max() and q_all[:, 5].min() > 2.9
        for i in cont:
            if model.joint_names[i] in (joints or model.joint_names):
                goal = target[(joints or list(model.joint_names)).index(model.joint_names[i])]
                turns = round((q0[i] - goal) / (2 * math.pi))
                assert abs(q_all[-1, i] - (goal + 2 * math.pi * turns)) < 0.1, (i, q_all[-1, i])
    q = wrap_near(q_all[:, idx], np.broadcast_to(target, (len(t), len(idx))),
                  np.broadcast_to(model.continuous[idx], (len(t), len(idx))))
    logged = designs_logged(ctl_out)
    assert list(logged) == ctl_names, ctl_out
    # eq. (12) from the paper's design on the raw URDF (Pinocchio's own parse, not the package's
    # model nor the controller's log): e0 the short way round for a continuous joint (nq = 2),
    # v_max the URDF's <limit velocity> (what `tvsl.v_max: []` means), a_max = 1, c_f = 3
    raw = pin.buildModelFromUrdf(example_robot_data_path(URDFS[name]))
    names = list(js[0].name)
    e0, v_urdf = [], []
    for j, goal in zip(ctl_names, target):
        joint = raw.joints[raw.getJointId(j)]
        e = q0[names.index(j)] - goal
        e0.append((e + math.pi) % (2 * math.pi) - math.pi if joint.nq == 2 else e)
        v_urdf.append(raw.velocityLimit[joint.idx_v])
    want = np.array([design.itae(d.A, d.e0, 3.0, t[-1])
                     for d in design.design_lines(e0, v_urdf, 1.0, 3.0)])
    got = metrics.evaluate(t, q, np.zeros_like(q), np.broadcast_to(target, q.shape),
                           np.zeros_like(q)).itae
    ratio = np.asarray(got) / want
    print(f'{name}: ITAE / eq. (12) per joint - 1: {np.round(ratio - 1, 6).tolist()}')
    # the user guide's "within 2e-4 of eq. (12) per joint" (measured at most 1.6e-4, TIAGo)
    assert np.abs(ratio - 1).max() <= printed('within NUM of eq. (12) per joint')
    np.testing.assert_allclose([logged[j]['e0'] for j in ctl_names], q[0] - target, atol=1e-12)
    # torque: every command within the URDF's limits (so arm_sim never clipped one), and the
    # controller counted no saturated step
    u = np.array([m.data for _, m in commands])
    assert len(u) >= N
    lim = model.effort_limits[idx]
    peak = np.abs(u).max(axis=0)
    print(f'{name}: peak torque / URDF limit {np.round(peak / lim, 3).tolist()}')
    assert np.all(peak < lim)
    m = re.search(r'saturated steps (.*)$', ctl_out, re.M)
    assert m and set(re.findall(r': (\d+)', m.group(1))) == {'0'}, ctl_out
    held = [i for i in range(model.n) if i not in idx]
    if held:
        # the gripper stays where it started: arm_sim's hold (w = 50 rad/s) deflects it by about
        # |D_ha ddq_a| / (D_hh w^2); with |ddq_a| <= a_max = 1 rad/s^2 and coupling ratios of a
        # few, that is ~1e-3. Panda's and Z1's are printed in the user guide (held to the digit
        # printed: measured Panda 0.372 mm, Z1 1.41 mrad); the others' 5e-3 bounds them
        drift = np.abs(q_all[:, held] - np.asarray(q0)[held]).max()
        print(f'{name}: held joints drifted at most {drift:.3g}')
        bound = {'panda': 1e-3 * printed("Panda's fingers stay within NUM mm", rounded=True),
                 'z1': 1e-3 * printed("Z1's gripper within NUM mrad", rounded=True)}
        assert drift < bound.get(name, 5e-3)


def test_panda_scenario_is_found_by_name_and_builds():
    """config/panda_tvsl.yaml (tvsl_demo panda): both sections build, the URDF limits apply,
    and every controlled joint has a designed line."""
    from tvsl_control.core.sim.scenario import load_scenario
    sc = load_scenario('panda')
    plant = build_plant(sc.plant)
    assert plant.model.n == 9 and plant.commanded == tuple(range(7))
    law = build_law(sc.controller, q_start=plant.q0[:7])
    designs = law.start(0.0, plant.q0[:7], np.zeros(7))
    np.testing.assert_array_equal(law.v_max, plant.model.velocity_limits[:7])
    np.testing.assert_array_equal(law.saturate.limits, plant.model.effort_limits[:7])
    assert all(d.branch != 'none' for d in designs)


def test_panda_with_its_fingers_held_in_process_equals_the_nodes_in_lockstep(ros):
    """config/panda_tvsl.yaml: arm_sim holds the two fingers (not in `joints`) and the controller
    locks them in its reduced model where measured; the in-process loop (core/sim/loop.py on
    core/sim/plant.py, the same plant object arm_sim wraps) gives every joint_states of the
    lockstep run through DDS, fingers included, to 1e-9 rad, and the effort the arm's joints
    were held at. Mutations that fail it: the plant's gripper hold removed (the fingers fall
    under gravity in-process), the in-process lock of the fingers removed (the law's model
    keeps them at 0 m, not 0.02 m), the end stops or the effort limits left out of one side."""
    from tvsl_control.core.sim.scenario import load_scenario
    duration = 1.0
    sc = load_scenario('panda')
    probe = Probe()
    try:
        states, refs, _, launch = start_lockstep_pair(ros, probe, params=str(sc.path),
                                                      sim_args=('-p', f'duration:={duration}'))
        probe.start()
        sim_proc, ctl_proc = launch()
        rc, sim_out = finish(ros, sim_proc)
        ctl_out = ros.stop(ctl_proc)
    finally:
        probe.close()
    print(sim_out, ctl_out, sep='\n')
    assert rc == 0, sim_out
    N = int(round(duration / T))
    js = by_stamp(states)
    stamps = sorted(js)
    assert stamps == [k * 2_000_000 for k in range(N + 1)]
    q = np.array([js[s].position for s in stamps])
    effort = np.array([js[s].effort for s in stamps])
    ref = sc.simulate(duration=duration)
    assert ref.q_model.shape == q.shape == (N + 1, 9)
    err = np.abs(q - ref.q_model).max(axis=0)
    print(f'max |q_DDS - q_in-process| per joint {err.tolist()}')
    assert err.max() < 1e-9
    np.testing.assert_allclose(effort[1:, :7], ref.u[:-1], rtol=0, atol=1e-9)
    # the fingers held, not resting on a stop: they moved (sub-millimetre) and came back
    fingers = q[:, 7:] - q[0, 7:]
    assert 0 < np.abs(fingers).max() < 5e-3
