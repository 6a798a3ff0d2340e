"""The sweep of example-robot-data's arms (issue 25), held against docs/robots.md.

`tools.robot_sweep.sweep` builds every arm URDF of the package as both nodes do,
with the arm as `joints` and with all joints, and runs 0.2 s of a lockstep motion through
arm_sim's plant step; the table it gives must be the one docs/robots.md shows (regenerate with
``python -m tools.robot_sweep --write``). Then the findings the docs state.
"""
from __future__ import annotations

import re
from importlib.metadata import version

import numpy as np

from tools import robot_sweep as rs


def _words() -> str:
    return ' '.join(rs.DOC.read_text().split())


def test_the_sweep_gives_the_table_of_docs_robots_md():
    outcomes = rs.sweep()
    text = rs.table(outcomes)
    assert rs._section(rs.DOC.read_text()) == text, (
        'docs/robots.md is not what the sweep gives: python -m tools.robot_sweep '
        '--write')
    got = {(o.urdf, o.case): o for o in outcomes}
    assert len(got) == 2 * len(rs.ARMS)
    # issue 25's robots: TIAGo's arm among 48 joints (two continuous), Kinova 5 of 6
    tiago = got[('tiago_description/robots/tiago.urdf', 'arm')]
    assert (tiago.result, tiago.n_joints, tiago.n_model) == ('ok', 7, 48)
    assert got[('kinova_description/robots/kinova.urdf', 'arm')].n_joints == 5
    # every refusal names its cause
    assert 'no name attribute' in got[('ur_description/urdf/ur3.urdf', 'all')].detail
    assert "['neck_yaw'] move no inertia" in got[('icub_description/robots/icub.urdf',
                                                  'all')].detail
    assert "['l_gripper_joint', 'r_gripper_joint']" in got[
        ('romeo_description/urdf/romeo_laas_small.urdf', 'all')].detail
    assert 'set tvsl.v_max' in got[('double_pendulum_description/urdf/double_pendulum.urdf',
                                    'all')].detail
    # SO-100's link and joint both named 'gripper': buildReducedModel threw before
    assert got[('so_arm_description/urdf/so100.urdf', 'arm')].result == 'ok'
    # "Saturation is physics: ... PR2's shoulder lift and wrist flex, the flying arm's first
    # joint, and the simple humanoids' waist with all joints, likewise."
    sat = lambda urdf, case: got[(urdf, case)].detail.split('torque saturated on ')[1].split(';')[0]
    assert sat('pr2_description/urdf/pr2.urdf', 'arm') == 'l_shoulder_lift_joint, l_wrist_flex_joint'
    assert sat('borinot_description/urdf/borinot_flying_arm_2.urdf', 'arm') == \
        'flying_arm_2__j_bl_link1'
    for urdf in ('simple_humanoid.urdf', 'simple_humanoid_classical.urdf'):
        assert sat('simple_humanoid_description/urdf/' + urdf, 'all') == 'WAIST_P, WAIST_R'
    # "Open: the human model with its left arm as `joints` ... diverges within 0.1 s; with all
    # its joints controlled it does not."
    within = float(re.search(r'the human model with its left arm as `joints` \(the rest held by '
                             r'arm_sim\) diverges within ([0-9.]+) s; with all its joints '
                             r'controlled it does not', _words())[1])
    human = got[('human_description/robots/human.urdf', 'arm')]
    assert human.result == 'diverged'
    assert float(re.search(r'at t = ([0-9.]+) s', human.detail)[1]) < within
    assert got[('human_description/robots/human.urdf', 'all')].result == 'ok'
    ok = [o for o in outcomes if o.result == 'ok']
    assert len(ok) >= 80
    # where nothing saturates, the motion is eq. (12)'s within 1 %
    for o in ok:
        if 'saturated' not in o.detail:
            lo, hi = map(float, o.detail.split('eq. (12) ')[1].split(';')[0].split('-'))
            assert 0.99 <= lo <= hi <= 1.01, o


def test_the_user_guide_counts_the_swept_files():
    """docs/user-guide.md: 'Every arm URDF of example-robot-data ..., N files with the arm as
    `joints` and with all joints, is swept': the sweep's list of files."""
    import re
    page = ' '.join((rs.DOC.parent / 'user-guide.md').read_text().split())
    m = re.search(r'legged robots\), (\d+) files with the arm as `joints` and with all joints, is '
                  r'swept', page)
    assert m and int(m.group(1)) == len(rs.ARMS), (m and m.group(1), len(rs.ARMS))


def test_the_sweep_runs_as_docs_robots_md_says():
    """docs/robots.md's account of the sweep: the package version it sweeps, the motion's
    settings, and Baxter's gravity torque at q = 0 against its limit."""
    words = _words()
    assert re.search(r'Every URDF of the installed example-robot-data \(([0-9.]+)\)',
                     words)[1] == version('example-robot-data')
    m = re.search(r'Each case then runs ([0-9.]+) s of a lockstep motion .*? RK4 with (\d+) '
                  r'sub-steps at T = ([0-9.]+) ms, .*? a_max = ([0-9.]+) rad/s\^2, c_f = ([0-9.]+) '
                  r'1/s .*? each controlled joint ([0-9.]+) rad \(or a quarter of its range\)', words)
    assert m, 'the settings sentence of docs/robots.md'
    assert (float(m[1]), int(m[2]), float(m[3]) * 1e-3, float(m[4]), float(m[5]), float(m[6])) == \
        (rs.DURATION, rs.SUBSTEPS, rs.T, rs.A_MAX, rs.C_F, rs.STEP) and rs.STEP_OF_RANGE == 0.25
    horizon = re.search(r"`ITAE / eq\. \(12\)` is the run's ITAE over the ([0-9.]+) s against "
                        r"eq\. \(12\) over the same horizon", words)[1]
    assert float(horizon) == rs.DURATION
    sub, of = map(int, re.search(r'Kinova \(all joints, and (\d+) of (\d+)\)', words).groups())
    kinova = 'kinova_description/robots/kinova.urdf'
    from tvsl_control.core.dynamics.load import load_model
    n = load_model('example-robot-data/' + kinova).n
    assert rs.ARMS[kinova][1] is None and (sub, of) == (n - 1, n)  # the arm: all but the last
    need, limit = map(int, re.search(r'Baxter at q = 0 needs (\d+) N m on `left_s1` against '
                                     r'gravity, beyond its (\d+) N m limit', words).groups())
    baxter = load_model('example-robot-data/baxter_description/urdf/baxter.urdf')
    i = baxter.joint_names.index('left_s1')
    q = np.clip(np.zeros(baxter.n), baxter.position_lower, baxter.position_upper)
    assert round(abs(baxter.gravity(q)[i])) == need
    assert baxter.effort_limits[i] == limit
