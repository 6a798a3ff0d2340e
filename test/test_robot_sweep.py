"""The sweep of example-robot-data's arms (issue 25), held against docs/robots.md.

`tools.robot_sweep.sweep` builds every arm URDF of the package as both nodes do,
with the arm as `joints` and with all joints, and runs 0.2 s of a lockstep motion through
arm_sim's plant step; the table it gives must be the one docs/robots.md shows (regenerate with
``python -m tools.robot_sweep --write``). Then the findings the docs state.
"""
from __future__ import annotations

from tools import robot_sweep as rs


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
    ok = [o for o in outcomes if o.result == 'ok']
    assert len(ok) >= 80
    # where nothing saturates, the motion is eq. (12)'s within 1 %
    for o in ok:
        if 'saturated' not in o.detail:
            lo, hi = map(float, o.detail.split('eq. (12) ')[1].split(';')[0].split('-'))
            assert 0.99 <= lo <= hi <= 1.01, o


def test_the_user_guide_counts_the_swept_files():
    """docs/user-guide.md: 'Every arm URDF of example-robot-data ..., 49 files with the arm as
    `joints` and with all joints, is swept': the sweep's list of files."""
    import re
    page = ' '.join((rs.DOC.parent / 'user-guide.md').read_text().split())
    m = re.search(r'legged robots\), (\d+) files with the arm as `joints` and with all joints, is '
                  r'swept', page)
    assert m and int(m.group(1)) == len(rs.ARMS), (m and m.group(1), len(rs.ARMS))
