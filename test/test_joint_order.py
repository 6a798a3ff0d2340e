"""`joints` in any order (issue 12): the controller's dynamics follow the names, not the index.

Every permutation of `joints` of paper 000's arm and of paper 001's SCARA runs against a plant
that maps the commands by the `joints` names (the test's own loop below: joint_states in the
model's order, mapped by name into the controller's order, and the command's data[i] applied
to the joint named joints[i]). The physics cannot depend on how the joints are listed, so each
run must give the trajectory of the model's own order. Before the fix (dynamics evaluated as if
`joints` were the model's order) the swapped planar arm diverged within 3 steps.

The node path is the same code (smc_controller builds its law with `build_law`, whose model is
the `JointView` of core/dynamics/joint_view.py); one case goes through both nodes over DDS.
"""
from __future__ import annotations

import itertools
import re
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.core.sim import integrate
from tvsl_control.core.params.tables import build_law, build_plant
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO
from test_nodes import Probe, by_stamp, finish, stamp_ns, start_lockstep_pair, wait_until

PAPER000 = str(REPO / 'config' / 'paper000_tvsl.yaml')
T = 0.002


def permuted(values: dict, order, names) -> dict:
    """The controller's per-joint values listed in `order` instead of the model's `names`."""
    n = len(names)
    idx = [names.index(j) for j in order]
    out = {**values, 'joints': list(order)}
    for k, v in values.items():
        if k == 'dsmc.delta_d' and len(v) == n * n:
            m = np.reshape(v, (n, n))
            out[k] = m[np.ix_(idx, idx)].reshape(-1).tolist()
        elif isinstance(v, list) and len(v) == n:
            out[k] = [v[i] for i in idx]
    return out


def run_by_names(plant: dict, controller: dict, steps: int):
    """Lockstep in-process: the plant publishes its model's order, the controller's state is
    mapped by name into `joints` order, and its command data[i] drives the joint joints[i]."""
    setup = build_plant(plant)
    model = setup.model
    names = list(model.joint_names)
    joints = controller.get('joints') or names
    to_ctl = [names.index(j) for j in joints]    # state as the controller maps it
    law = build_law(controller, q_start=setup.q0[to_ctl])
    data = model.create_data()
    q, dq = setup.q0.copy(), setup.dq0.copy()
    law.start(0.0, q[to_ctl], dq[to_ctl])
    traj, torque = [q.copy()], []
    for k in range(steps):
        out = law.step(k * T, q[to_ctl], dq[to_ctl])
        u = np.zeros(model.n)
        for i, j in enumerate(joints):          # the plant maps the command by name
            u[names.index(j)] = out.u[i]
        q, dq = integrate.step(model, data, q, dq, u, k * T, T, setup.disturbance)
        traj.append(q.copy())
        torque.append(u)
    return np.array(traj), np.array(torque)


CASES = [('paper000', 'tvsl'), ('paper000', 'tvsl_discrete'), ('paper001_dlsmc', 'dlsmc'),
         ('paper001_dtsmc', 'dtsmc')]


@pytest.mark.parametrize('scenario,law', CASES)
def test_every_joint_order_gives_the_same_motion(scenario, law):
    sc = load_scenario(scenario)
    ctl = {**sc.controller, 'law': law}
    names = list(build_plant(sc.plant).model.joint_names)
    steps = 500  # 1 s: the lines are rotating, the torques large (the defect diverged in 3)
    want_q, want_u = run_by_names(sc.plant, ctl, steps)
    assert np.all(np.isfinite(want_q))
    for order in itertools.permutations(names):
        got_q, got_u = run_by_names(sc.plant, permuted(ctl, order, names), steps)
        # The same loop but for the order of the products (D permuted at the boundary):
        # rounding differences of 1e-16 that the sampled loop carries, far below 1e-9 rad
        err = np.max(np.abs(got_q - want_q))
        print(f'{scenario} {law} joints {order}: max |dq| against the model order {err:.3g}')
        assert err < 1e-9, order
        # The torque answers that state: DTSMC's (lambda/T)((e_p + T e_v)^p - e_p^p) has the
        # gain (lambda/T) p |x|^(p-1) D^ ~ 5e4 N m/rad near the surface, so the 1.5e-11 rad
        # a host with AVX-512 kernels (other BLAS and power rounding) leaves after 500 steps
        # moves it by 8e-7 N m of its 3.6e3 (0 on AVX2 hosts). Hence a bound relative to the
        # run's largest torque, 1e-8 of it: 36 uN m for DTSMC, 0.1 uN m for paper 000 -- the
        # dynamics in the wrong order were off by N m within 3 steps.
        np.testing.assert_allclose(got_u, want_u, rtol=1e-7,
                                   atol=max(1e-8 * np.max(np.abs(want_u)), 1e-12))


def test_swapped_joints_through_the_nodes_over_dds(ros):
    """arm_sim and smc_controller both with joints [joint2, joint1], lockstep over DDS, and
    distinct effort limits that bind on joint 2 only (2 N m against its peak 2.7; joint 1's 12
    against 10.8): the controller's `effort_limits` in `joints` order, arm_sim's in the URDF's
    (the user guide). The states equal the in-process run of paper 000 in the model's order with
    the same limits; the commands' data[i], `~/reference` and `~/sliding` are in `joints` order
    (s, c and the switching gain of each joint equal the in-process run's), and the controller
    counts its saturated steps on joint 2 alone, as many as in-process. Mutations that fail it:
    either node taking its effort_limits in the other order (joint 1 then saturates at 2 N m:
    q off by 2 rad), `~/sliding` published in the model's order."""
    duration = 1.0
    sc = load_scenario(PAPER000)
    limits = {'joint1': 12.0, 'joint2': 2.0}
    sc = sc.with_overrides(plant={'effort_limits': [limits['joint1'], limits['joint2']]},
                           controller={'effort_limits': [limits['joint1'], limits['joint2']]})
    order = ['joint2', 'joint1']
    ctl = permuted(sc.controller, order, ['joint1', 'joint2'])
    assert ctl['effort_limits'] == [limits[j] for j in order]
    args = ['-p', 'joints:=[joint2, joint1]']
    for k in ('target_positions', 'tvsl.c_f', 'tvsl.gamma', 'effort_limits'):
        args += ['-p', f'{k}:={ctl[k]}']
    probe = Probe()
    try:
        commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
        states, refs, sliding, launch = start_lockstep_pair(
            ros, probe, sim_args=('-p', f'duration:={duration}', '-p', 'joints:=[joint2, joint1]',
                                  '-p', f"effort_limits:={sc.plant['effort_limits']}"),
            ctl_args=tuple(args))
        probe.start()
        sim, ctl_proc = launch()
        rc, sim_out = finish(ros, sim)
        N = int(round(duration / T))
        if rc == 0:
            wait_until(lambda: refs and stamp_ns(refs[-1][1]) >= N * 2_000_000, 30.0,
                       'the reference of the last state')
        stopped = time.monotonic()  # what comes after: the stop_action's hold command
        ctl_out = ros.stop(ctl_proc)
    finally:
        probe.close()
    print(sim_out, ctl_out, sep='\n')
    assert rc == 0, sim_out
    js = by_stamp(states)
    assert sorted(js) == [k * 2_000_000 for k in range(N + 1)]
    stamps = sorted(js)
    assert list(js[0].name) == ['joint1', 'joint2'], 'joint_states: the model order'
    q = np.array([js[s].position for s in stamps])
    ref = sc.simulate(duration=duration)
    err = np.max(np.abs(q - ref.q[:len(q)]))
    print(f'DDS with joints [joint2, joint1] against the in-process run: max |dq| = {err:.3g}')
    assert err < 1e-9  # the same sampled loop (test_nodes' lockstep bound)
    rf = by_stamp(refs)
    assert list(next(iter(rf.values())).name) == order
    np.testing.assert_allclose(next(iter(rf.values())).position, ctl['target_positions'])
    assert isinstance(js[0], JointState)
    # the torque: in joints order, joint 2's at its 2 N m on the steps in-process saturates
    perm = [1, 0]  # model order -> joints order
    assert len(ref.u) == N + 1  # the controller answers states 0..N
    sat = ref.saturated.sum(axis=0)
    print(f'in-process saturated steps per model joint {sat.tolist()}')
    assert sat[0] == 0 and sat[1] > 50
    u = np.array([m.data for t, m in commands if t < stopped])
    assert N - 10 <= len(u) <= N + 1  # the probe may miss the first few (discovery)
    np.testing.assert_allclose(u, ref.u[N + 1 - len(u):][:, perm], rtol=0, atol=1e-9)
    assert np.abs(u[:, 0]).max() == limits['joint2'] and np.abs(u[:, 1]).max() < limits['joint1']
    m = re.search(r'saturated steps (.*)$', ctl_out, re.M)
    assert m, ctl_out
    assert m.group(1).strip() == f'joint2: {sat[1]}, joint1: 0', m.group(1)
    # ~/sliding: position s, velocity c(t), effort the switching gain, each in joints order
    sl = by_stamp(sliding)
    assert len(sl) > N - 10 and all(list(msg.name) == order for msg in sl.values())
    ks = [st // 2_000_000 for st in sorted(sl)]
    for field, want in (('position', ref.s), ('velocity', ref.c), ('effort', ref.gain)):
        got = np.array([getattr(sl[st], field) for st in sorted(sl)])
        np.testing.assert_allclose(got, want[ks][:, perm], rtol=0, atol=1e-9, err_msg=field)
