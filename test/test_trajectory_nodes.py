"""smc_controller's ~/joint_trajectory over DDS: trajectories published as a planner would.

The probe publishes trajectory_msgs/JointTrajectory with plain rclpy on
``smc_controller/joint_trajectory``; the controller and arm_sim run as processes. The tracked
reference (``~/reference``) is held to this file's own spline evaluation (Hermite / solved
quintic, written here from the points, not the product's module), the lockstep run to the
in-process loop driven by the same trajectory.
"""
from __future__ import annotations

import re
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration as RclpyDuration
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.core.control.trajectory import Spline, waypoints

from conftest import REPO
from test_nodes import by_stamp, finish, probe, start_lockstep_pair, stamp_ns, wait_until  # noqa: F401

T = 0.002
DTSMC = str(REPO / 'config' / 'paper001_dtsmc.yaml')
DLSMC = str(REPO / 'config' / 'paper001_dlsmc.yaml')
PAPER000 = str(REPO / 'config' / 'paper000_tvsl.yaml')
SCARA = ['joint1', 'joint2', 'joint3']
Q0 = np.array([0.3, -0.3, 0.1])


def traj_msg(names, points, stamp_s: float = 0.0, effort=()) -> JointTrajectory:
    """points: (time_from_start [s], positions, velocities, accelerations); `effort` given to
    every point."""
    msg = JointTrajectory()
    msg.header.stamp.sec, ns = divmod(int(round(stamp_s * 1e9)), 1_000_000_000)
    msg.header.stamp.nanosec = ns
    msg.joint_names = list(names)
    for tfs, pos, vel, acc in points:
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in pos]
        p.velocities = [float(x) for x in vel]
        p.accelerations = [float(x) for x in acc]
        p.effort = [float(x) for x in effort]
        sec, nsec = divmod(int(round(tfs * 1e9)), 1_000_000_000)
        p.time_from_start = Duration(sec=sec, nanosec=nsec)
        msg.points.append(p)
    return msg


def hermite(t, T_, p0, v0, a0, p1, v1, a1, kind):
    """Independent segment evaluation: (q, dq) at t in [0, T_] of the linear, cubic (Hermite
    basis) or quintic (its 6x6 boundary-value system solved) segment."""
    p0, v0, a0, p1, v1, a1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1, v1, a1))
    if kind == 'linear':
        return p0 + (p1 - p0) * t / T_, (p1 - p0) / T_
    if kind == 'cubic':
        s = t / T_
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, \
            s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, \
            3 * s**2 - 2 * s
        q = h00 * p0 + h10 * T_ * v0 + h01 * p1 + h11 * T_ * v1
        dq = (d00 * p0 + d10 * T_ * v0 + d01 * p1 + d11 * T_ * v1) / T_
        return q, dq
    M = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                  [1, T_, T_**2, T_**3, T_**4, T_**5],
                  [0, 1, 2 * T_, 3 * T_**2, 4 * T_**3, 5 * T_**4],
                  [0, 0, 2, 6 * T_, 12 * T_**2, 20 * T_**3]])
    c = np.linalg.solve(M, np.vstack([p0, v0, a0, p1, v1, a1]))
    pw = np.array([t**k for k in range(6)])
    dpw = np.array([k * t**(k - 1) if k else 0.0 for k in range(6)])
    return pw @ c, dpw @ c


def expected(t, start, before, points, kind):
    """The reference JTC's spline gives at t [s] after the take-in: `before` = (q, dq, ddq) at 0,
    `points` as traj_msg's (all of one `kind`), time_from_start counted from `start`."""
    knots = [(start + tfs, np.asarray(p), np.asarray(v or np.zeros(len(p))),
              np.asarray(a or np.zeros(len(p)))) for tfs, p, v, a in points]
    if knots[0][0] > 0:
        knots.insert(0, (0.0, *map(np.asarray, before)))
    if t >= knots[-1][0]:
        return knots[-1][1], np.zeros(len(knots[-1][1]))
    for (ta, pa, va, aa), (tb, pb, vb, ab) in zip(knots, knots[1:]):
        if ta <= t < tb:
            return hermite(t - ta, tb - ta, pa, va, aa, pb, vb, ab, kind)
    raise AssertionError(f't = {t} before the trajectory')


def diagnostics_values(diags) -> dict:
    status = [s for _, m in diags for s in m.status if s.name.startswith('smc_controller')]
    return {kv.key: kv.value for kv in status[-1].values} if status else {}


CUBIC = [(1.0, [0.6, 0.0, 0.15], [0.3, 0.2, 0.0], []),
         (2.0, [0.9, -0.4, 0.05], [0.0, -0.2, 0.0], []),
         (3.0, [0.5, -0.2, 0.1], [0.0, 0.0, 0.0], [])]

# each refused, with the rule the log and /diagnostics name
BAD = {
    'unknown joints': traj_msg(['joint1', 'joint2', 'elbow'], [(1.0, [0, 0, 0], [], [])]),
    'duplicate joint names': traj_msg(['joint1', 'joint1', 'joint3'], [(1.0, [0, 0, 0], [], [])]),
    'partial joints': traj_msg(['joint1', 'joint2'], [(1.0, [0, 0], [], [])]),
    'sizes differ': traj_msg(SCARA, [(1.0, [0, 0], [], [])]),
    'non-finite value': traj_msg(SCARA, [(1.0, [0, float('nan'), 0], [], [])]),
    'time not increasing': traj_msg(SCARA, [(1.0, [0, 0, 0], [], []), (1.0, [0, 0, 0], [], [])]),
    'outside position limits': traj_msg(SCARA, [(1.0, [0, 0, 5.0], [], [])]),
    'velocity at the end': traj_msg(SCARA, [(1.0, [0, 0, 0.1], [0.1, 0, 0], [])]),
    'no joint names': traj_msg([], [(1.0, [], [], [])]),
    'no points': traj_msg(SCARA, []),
    'positions missing': traj_msg(SCARA, [(1.0, [], [0, 0, 0], [])]),
    'accelerations without velocities': traj_msg(SCARA, [(1.0, [0, 0, 0.1], [], [0, 0, 0])]),
    'effort given': traj_msg(SCARA, [(1.0, [0, 0, 0.1], [], [])], effort=[0.0, 0.0, 0.0]),
    # stamped 1 ns, its only point at time_from_start 0: ends before any state after the first
    'ends in the past': traj_msg(SCARA, [(0.0, [0, 0, 0.1], [], [])], stamp_s=1e-9),
}


def _start_controller(ros, probe, pub, params, *args):
    """smc_controller started with `params` and `args`, once it hears the trajectory
    publisher `pub` and the probe hears its reference and sliding topics."""
    ctl = ros.start('tvsl_control.nodes.smc_controller', '--ros-args', '--params-file', params,
                    *args)
    wait_until(lambda: pub.get_subscription_count() > 0, 30.0, 'the trajectory subscriber')
    for topic in ('smc_controller/reference', 'smc_controller/sliding'):
        wait_until(lambda: probe.subs[topic].get_publisher_count() > 0, 30.0, topic)
    return ctl


@pytest.mark.parametrize('config', [DTSMC, DLSMC], ids=['dtsmc', 'dlsmc'])
def test_dsmc_tracks_a_trajectory_in_lockstep_and_refusals_change_nothing(ros, probe, config):
    """Paper 001's SCARA, DTSMC and DLSMC: a cubic trajectory sent before the first state is
    taken in at t = 0; the reference is the spline, the run is the in-process one; bad
    trajectories sent mid-run are refused by rule and the reference stays the first one's."""
    duration = 4.0
    states, refs, _, launch = start_lockstep_pair(
        ros, probe, params=config)
    motions = probe.collect(JointState, 'smc_controller/motion')
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    pub = probe.node.create_publisher(JointTrajectory, 'smc_controller/joint_trajectory',
                                      QoSProfile(depth=10))
    probe.start()
    ctl = _start_controller(ros, probe, pub, config, '-p', 'reference.type:=setpoint')
    pub.publish(traj_msg(SCARA, CUBIC))
    time.sleep(0.5)  # the controller holds it pending until the first state
    sim = ros.start('tvsl_control.nodes.arm_sim', '--ros-args', '--params-file', config,
                    '-p', 'wait_for_subscribers:=2', '-p', f'duration:={duration}')
    # a state after the first answered (the controller's last_ns > 1 ns: 'ends in the past')
    wait_until(lambda: refs and stamp_ns(refs[-1][1]) > 0, 30.0, 'a second reference')
    for msg in BAD.values():  # one at a time: more than the depth (10) at once could be lost
        pub.publish(msg)
        assert pub.wait_for_all_acked(RclpyDuration(seconds=10.0))
    rc, sim_out = finish(ros, sim)
    N = int(round(duration / T))
    wait_until(lambda: refs and stamp_ns(refs[-1][1]) >= N * 2_000_000, 30.0, 'last reference')
    wait_until(lambda: int(diagnostics_values(diags).get('trajectories refused', 0)) == len(BAD),
               10.0, 'the refusals on /diagnostics')
    ctl_out = ros.stop(ctl)
    print(ctl_out)
    assert rc == 0, sim_out
    for rule in BAD:
        assert f'trajectory refused ({rule})' in ctl_out, rule
    diag = diagnostics_values(diags)
    print(diag)
    assert diag['trajectories received'] == str(len(BAD) + 1)
    for rule in BAD:
        assert diag[f'trajectories refused: {rule}'] == '1', rule
    # one motion: the trajectory's, from the first state
    assert [stamp_ns(m) for _, m in motions] == [0]

    js, rf = by_stamp(states), by_stamp(refs)
    stamps = sorted(rf)
    assert len(stamps) > 0.8 * (N + 1)
    want = np.array([np.concatenate(expected(s * 1e-9, 0.0, (Q0, 0 * Q0, 0 * Q0), CUBIC,
                                             'cubic')) for s in stamps])
    got = np.array([list(rf[s].position) + list(rf[s].velocity) for s in stamps])
    err = np.max(np.abs(got - want))
    print(f'max |reference - independent cubic| = {err:.3g}')
    assert err < 1e-9

    # the same loop in-process, driven by the same trajectory
    sc = load_scenario(config).with_overrides(controller={'reference.type': 'setpoint'})
    pts = [(tfs, p, v, a, []) for tfs, p, v, a in CUBIC]
    spline = Spline(waypoints(SCARA, SCARA, pts), 0.0, (Q0, 0 * Q0, 0 * Q0))
    ref = sc.simulate(duration=duration, reference=spline)
    q = np.array([js[s].position for s in sorted(js)])
    err_q = np.max(np.abs(q - ref.q))
    print(f'max |q_DDS - q_in-process| = {err_q:.3g}; tracking error at the end '
          f'{np.abs(ref.q[-1] - ref.q_d[-1]).max():.3g}')
    assert err_q < 1e-9
    assert re.search(r'trajectory accepted: 3 points over 3 s \(cubic\)', ctl_out)


QUINTIC = [(1.0, [0.4, -0.2, 0.12], [0.2, 0.1, 0.0], [0.0, 0.1, 0.0]),
           (3.0, [0.7, 0.1, 0.08], [0.1, 0.2, -0.02], [-0.2, 0.0, 0.0]),
           (6.0, [0.9, 0.3, 0.1], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])]
REPLACEMENT = [(0.5, [0.5, 0.0, 0.1], [], []), (1.0, [0.2, -0.1, 0.05], [], [])]
# s of wall time between the replacement's publish and its stamp (its delivery and one pass of
# the controller's loop take ~1-5 ms here; the rest is room for a loaded machine)
MARGIN_WALL = 0.5


def test_a_stamped_trajectory_replaces_the_running_one_at_its_stamp(ros, probe):
    """DTSMC, lockstep: a quintic trajectory from the first state; mid-way one stamped ahead
    (positions only: linear) replaces what is left of it from that state, starting from the
    quintic's reference state there.

    The stamp is chosen during the run: the latest reference seen plus MARGIN_WALL s of wall
    time at the real-time factor measured just before, so that the message is in the
    controller before the lockstep reaches the stamp however fast or slow the machine runs it
    (checked: acknowledged before a reference at the stamp was seen). arm_sim runs until the
    replacement has ended, then is stopped."""
    states, refs, _, _ = start_lockstep_pair(ros, probe, params=DTSMC)
    motions = probe.collect(JointState, 'smc_controller/motion')
    pub = probe.node.create_publisher(JointTrajectory, 'smc_controller/joint_trajectory',
                                      QoSProfile(depth=10))
    probe.start()
    ctl = _start_controller(ros, probe, pub, DTSMC, '-p', 'reference.type:=setpoint')
    pub.publish(traj_msg(SCARA, QUINTIC))
    assert pub.wait_for_all_acked(RclpyDuration(seconds=10.0))
    sim = ros.start('tvsl_control.nodes.arm_sim', '--ros-args', '--params-file', DTSMC,
                    '-p', 'wait_for_subscribers:=2', '-p', 'duration:=30.0')
    wait_until(lambda: len(refs) > 0, 30.0, 'the first reference')
    wall0, ns0 = refs[-1][0], stamp_ns(refs[-1][1])
    time.sleep(0.3)
    wall1, ns1 = refs[-1][0], stamp_ns(refs[-1][1])
    rtf = (ns1 - ns0) * 1e-9 / (wall1 - wall0) if wall1 > wall0 else 0.0
    T_ns = int(round(T * 1e9))
    switch_ns = -(-(ns1 + max(round(rtf * MARGIN_WALL * 1e9), 50 * T_ns)) // T_ns) * T_ns
    switch = switch_ns * 1e-9
    print(f'real-time factor {rtf:.3g}: the replacement stamped {switch:.3f} s, '
          f'{switch - ns1 * 1e-9:.3f} s after the latest reference seen')
    assert switch < QUINTIC[-1][0], 'mid-trajectory: the machine runs the lockstep too fast'
    pub.publish(traj_msg(SCARA, REPLACEMENT, stamp_s=switch))
    assert pub.wait_for_all_acked(RclpyDuration(seconds=10.0))
    assert stamp_ns(refs[-1][1]) < switch_ns, 'the replacement arrived after its stamp'
    end_ns = switch_ns + round((REPLACEMENT[-1][0] + 0.2) * 1e9)
    wait_until(lambda: stamp_ns(refs[-1][1]) >= end_ns, 60.0, 'the end of the replacement')
    sim_out = ros.stop(sim)
    ctl_out = ros.stop(ctl)
    print(ctl_out)
    assert 'stopped:' in sim_out, sim_out
    # taken in at its stamp (not when it arrived)
    assert f'trajectory taken in at stamp {switch:.6f} s' in ctl_out
    assert [stamp_ns(m) for _, m in motions] == [0, switch_ns]

    rf = by_stamp(refs)
    zero = np.zeros(3)
    # the quintic's state at the switch, by this file's own evaluation (ddq by differences
    # of the independent dq: the replacement is linear, so only q is used)
    q_sw, _ = expected(switch, 0.0, (Q0, zero, zero), QUINTIC, 'quintic')
    worst = 0.0
    for s in sorted(rf):
        t = s * 1e-9
        if s < switch_ns:
            want = expected(t, 0.0, (Q0, zero, zero), QUINTIC, 'quintic')
        else:  # a linear segment from the state before to the first point, then on
            want = expected((s - switch_ns) * 1e-9, 0.0, (q_sw, zero, zero), REPLACEMENT,
                            'linear')
        got = (np.array(rf[s].position), np.array(rf[s].velocity))
        worst = max(worst, np.abs(got[0] - want[0]).max(), np.abs(got[1] - want[1]).max())
    print(f'max |reference - independent quintic, then linear| = {worst:.3g}')
    assert worst < 1e-9
    assert len(rf) > 0.8 * (max(rf) // T_ns + 1)


WAYPOINTS = [(1.0, [0.5, 0.4], [], []), (2.0, [-0.3, 0.2], [], []), (3.0, [0.2, -0.4], [], [])]


@pytest.mark.parametrize('law', ['tvsl_discrete', 'tvsl'])
def test_tvsl_moves_through_waypoints_one_set_point_motion_each(ros, probe, law):
    """tvsl_discrete and law (5) on paper 000's arm: each point a set-point motion of section
    3, started where the segment towards it starts (0, 1, 2 s after the take-in), announced on
    ~/motion; a trajectory with velocities is refused (the law stops at every point)."""
    duration = 6.0
    states, refs, _, _ = start_lockstep_pair(ros, probe, params=PAPER000)
    motions = probe.collect(JointState, 'smc_controller/motion')
    pub = probe.node.create_publisher(JointTrajectory, 'smc_controller/joint_trajectory',
                                      QoSProfile(depth=10))
    probe.start()
    ctl = _start_controller(ros, probe, pub, PAPER000, '-p', f'law:={law}')
    pub.publish(traj_msg(['joint2', 'joint1'], [(1.0, [0.1, 0.2], [0.5, 0.0], []),
                                                (2.0, [0.1, 0.3], [0.0, 0.0], [])]))
    pub.publish(traj_msg(['joint1', 'joint2'], WAYPOINTS))
    time.sleep(0.5)
    sim = ros.start('tvsl_control.nodes.arm_sim', '--ros-args', '--params-file', PAPER000,
                    '-p', 'wait_for_subscribers:=2', '-p', f'duration:={duration}')
    rc, sim_out = finish(ros, sim)
    N = int(round(duration / T))
    wait_until(lambda: refs and stamp_ns(refs[-1][1]) >= N * 2_000_000, 30.0, 'last reference')
    ctl_out = ros.stop(ctl)
    print(ctl_out)
    assert rc == 0, sim_out
    assert 'trajectory refused (law cannot take it): point 0 gives a nonzero velocity' in ctl_out
    starts = [stamp_ns(m) for _, m in motions]
    assert starts == [0, 1_000_000_000, 2_000_000_000], starts
    rf, js = by_stamp(refs), by_stamp(states)
    for s in sorted(rf):
        k = min(int(s // 1_000_000_000), 2)
        assert list(rf[s].position) == WAYPOINTS[k][1], s
        assert list(rf[s].velocity) == [0.0, 0.0]
    # each motion's e(0) on ~/motion is the state there minus its point
    for (_, m), (_, p, _, _) in zip(motions, WAYPOINTS):
        np.testing.assert_allclose(m.position, np.array(js[stamp_ns(m)].position) - p,
                                   atol=1e-12)
    q_end = np.array(js[max(js)].position)
    print(f'final error {q_end - WAYPOINTS[-1][1]}')
    # c_f = [1, 2] 1/s: after t_f the error decays as exp(-c_f t); 4 s after the last start
    # (0.5 rad away) it is 0.014 rad on joint 1 with the discrete TVSL (measured). Law (5) as
    # printed, sampled at 2 ms and started while the arm moves, leaves its line (0.066 rad
    # measured): for it, only that the last motion converges, |e| down to a quarter of its e(0)
    e0_last = np.abs(np.array(motions[-1][1].position)).max()
    bound = 0.03 if law == 'tvsl_discrete' else 0.25 * e0_last
    assert np.abs(q_end - WAYPOINTS[-1][1]).max() < bound, (law, e0_last)


def test_a_controller_not_active_refuses_a_trajectory_naming_why(ros, probe):
    """autostart false: the node waits unconfigured; a trajectory then is refused ('not
    active', with the lifecycle state), and nothing else happens to it."""
    pub = probe.node.create_publisher(JointTrajectory, 'smc_controller/joint_trajectory',
                                      QoSProfile(depth=10))
    probe.start()
    ctl = ros.start('tvsl_control.nodes.smc_controller', '--ros-args', '--params-file', DTSMC,
                    '-p', 'autostart:=false')
    wait_until(lambda: pub.get_subscription_count() > 0, 30.0, 'the trajectory subscriber')
    pub.publish(traj_msg(SCARA, CUBIC))
    assert pub.wait_for_all_acked(RclpyDuration(seconds=10.0))
    time.sleep(0.5)  # the controller's loop takes it
    out = ros.stop(ctl)
    print(out)
    assert re.search(r'trajectory refused \(not active\): the controller is not active '
                     r'\(lifecycle state unconfigured\)', out), out
    assert 'trajectory accepted' not in out and 'Traceback' not in out
