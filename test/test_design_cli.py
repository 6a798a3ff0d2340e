"""tvsl_design as a user types it: negative lists as their own arguments, --joints (a subset of
the model's joints, the others held) and its notes. Each run is the installed module's main()
in its own process, argv as a shell hands it over."""
import json
import math
import subprocess
import sys

import pytest

CLI = [sys.executable, '-m', 'tvsl_control.cli.tvsl_design']


def run(*args, check=True):
    out = subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=60)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def test_negative_lists_as_separate_arguments():
    """argparse takes '-0.2,-1.2' for an option ('expected one argument'); the tool joins it to
    its option, so both spellings give the same design."""
    spaced = run('--e0', '-3.14159,1.0472', '--v-max', '2', '--a-max', '4', '--c-f', '1,2',
                 '--json').stdout
    joined = run('--e0=-3.14159,1.0472', '--v-max', '2', '--a-max', '4', '--c-f', '1,2',
                 '--json').stdout
    assert spaced == joined
    joints = json.loads(spaced)['joints']
    assert joints[0]['e0'] == -3.14159 and [j['branch'] for j in joints] == ['v3', 'a']
    model = ('--model', 'planar_2dof', '--a-max', '4', '--c-f', '1', '--json')
    a = json.loads(run(*model, '--q0', '-0.2,-1.2', '--target', '-0.5,0.3').stdout)
    b = json.loads(run(*model, '--q0=-0.2,-1.2', '--target=-0.5,0.3').stdout)
    assert a == b
    assert [j['e0'] for j in a['joints']] == pytest.approx([0.3, -1.5], abs=1e-15)
    # a word that is not a number list after a list option is still an option: refused
    bad = run('--e0', '--v-max', '2', '--a-max', '4', '--c-f', '1', check=False)
    assert bad.returncode == 2 and 'expected one argument' in bad.stderr


def test_joints_subset_designs_those_joints_with_the_others_held():
    """scara_3dof with --joints joint3,joint1: the rows in that order, joint2 held at 0; the same
    lines and peak torques as the whole model's design with joint2 at rest at 0 (the full
    model's RNEA against the reduced model's: independent of the subset code)."""
    sub = json.loads(run('--model', 'scara_3dof', '--joints', 'joint3,joint1', '--q0',
                         '-0.2,-1.2', '--target', '0.1,0.3', '--a-max', '4,3', '--c-f', '1',
                         '--effort-limits', '100,50', '--json').stdout)
    full = json.loads(run('--model', 'scara_3dof', '--q0', '-1.2,0,-0.2', '--target',
                          '0.3,0,0.1', '--a-max', '3,4,4', '--c-f', '1', '--effort-limits',
                          '50,100,100', '--json').stdout)
    assert [j['name'] for j in sub['joints']] == ['joint3', 'joint1']
    assert sub['held'] == {'joint2': 0.0} and full['held'] == {}
    by_name = {j['name']: j for j in full['joints']}
    for j in sub['joints']:
        f = by_name[j['name']]
        for key in ('e0', 'A', 't_f', 'itae', 'branch', 'a_max', 'effort_limit'):
            assert j[key] == f[key], (j['name'], key)
        # the same torque in another model (reduced vs full): rounding apart
        assert j['peak_torque'] == pytest.approx(f['peak_torque'], rel=1e-9)
    text = run('--model', 'scara_3dof', '--joints', 'joint1', '--q0', '0.5', '--target', '0',
               '--a-max', '4', '--c-f', '1').stdout
    assert 'held (not in --joints): joint2 = 0, joint3 = 0' in text
    # refusals name the rule
    bad = run('--model', 'scara_3dof', '--joints', 'joint1,wrist', '--q0', '0,0', '--target',
              '1,1', '--c-f', '1', check=False)
    assert bad.returncode == 2 and "['wrist'] not joints of scara_3dof" in bad.stderr
    bad = run('--model', 'scara_3dof', '--joints', 'joint1', '--q0', '0,0', '--target', '1',
              '--c-f', '1', check=False)
    assert bad.returncode == 2 and 'q0 has 2 values' in bad.stderr, bad.stderr
    bad = run('--joints', 'joint1', '--e0', '1', '--v-max', '1', '--a-max', '1', '--c-f', '1',
              check=False)
    assert bad.returncode == 2 and '--joints needs --model' in bad.stderr


def test_a_held_joint_in_a_torque_limited_design():
    """planar_2dof, joint2 held at 0 (q0 = target), joint1's limit binding: the whole model's
    design (held joint in the lines; its path was a scalar among arrays, ValueError 'setting an
    array element with a sequence') equals the design of --joints joint1 (joint2 locked at 0 in
    the reduced model, no held line)."""
    args = ('--model', 'planar_2dof', '--a-max', '20', '--c-f', '3', '--json')
    full = json.loads(run(*args, '--q0', '1,0', '--target', '-0.5,0', '--effort-limits',
                          '14,100').stdout)
    sub = json.loads(run(*args, '--joints', 'joint1', '--q0', '1', '--target', '-0.5',
                         '--effort-limits', '14').stdout)
    assert full['binding_joint'] == sub['binding_joint'] == 'joint1'
    assert 0.0 < full['scale'] < 1.0
    assert full['scale'] == pytest.approx(sub['scale'], rel=1e-9)
    j1, s1 = full['joints'][0], sub['joints'][0]
    assert j1['branch'] == s1['branch'] == 'torque'
    assert j1['A'] == pytest.approx(s1['A'], rel=1e-9)
    assert j1['peak_torque'] == pytest.approx(14.0, rel=1e-6)
    assert full['joints'][1]['branch'] == 'none'


def test_torque_design_with_joints_in_another_order_than_the_models():
    """A controller's joints in its own order (a JointView that permutes): the torque design
    evaluated the reduced model, which is in the model's order, on rows in the view's order,
    and its friction term failed (ValueError 'operands could not be broadcast') -- so
    tvsl.torque_feasible could not start a motion of such a controller.
    Now the design is the model-order one, permuted: the same scale and peaks to the bit."""
    import numpy as np

    from tvsl_control.core.dynamics.load import load_model
    from tvsl_control.core.dynamics.joint_view import JointView
    from tvsl_control.core.design.torque import design_motion

    arm = load_model('scara_3dof')  # with friction (eq. 49)
    o = [2, 0, 1]
    view = JointView(arm, None, [arm.joint_names[i] for i in o])
    q0, qd = np.array([0.6, -0.5, 0.1]), np.array([-0.2, 0.3, 0.0])
    lim = np.array([60.0, 15.0, 80.0])  # joint2's binds
    got = design_motion(view, q0[o], qd[o], 2.0, 8.0, 3.0, effort_limits=lim[o])
    want = design_motion(arm, q0, qd, 2.0, 8.0, 3.0, effort_limits=lim)
    assert 0.0 < want.scale < 1.0 and got.scale == want.scale
    assert view.joint_names[got.binding] == arm.joint_names[want.binding] == 'joint2'
    assert [d.peak_torque for d in got.lines] == [want.lines[i].peak_torque for i in o]
    assert [d.A for d in got.lines] == [want.lines[i].A for i in o]


def test_no_a_inf_note_for_held_joints_or_with_a_max():
    """The 'A = inf ... give --a-max' note is for a moving joint whose line no acceleration
    limit shapes: not a held one (e0 = 0, no line), and not when --a-max was given."""
    base = ('--model', 'planar_2dof', '--q0', '1,0', '--target', '0,0', '--c-f', '1')
    out = run(*base)
    assert out.stderr.count('A = inf') == 1 and 'joint1: A = inf' in out.stderr, out.stderr
    out = run(*base, '--a-max', 'inf')
    assert 'A = inf' not in out.stderr, out.stderr
    assert math.isinf(float(out.stdout.split('\n')[1].split()[2]))  # A of joint1 is inf
    held = run('--model', 'scara_3dof', '--joints', 'joint1', '--q0', '0.5', '--target', '0',
               '--c-f', '1')
    assert held.stderr.count('A = inf') == 1, held.stderr  # joint1 only: held ones are silent


def test_help_says_how():
    text = run('--help').stdout
    assert '--q0 -0.2,-1.2' in text and '--joints' in text


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))


def test_the_docs_baxter_example_as_printed():
    """docs/results.md's tvsl_design example on Baxter's left arm, its arguments read from
    the page, and its parenthesis: 'left_s1 peaks at 49.1 of its 50 N m; the 12 other joints
    held at 0'. Fails if the page's numbers or the torque design change."""
    import re
    import shlex
    from pathlib import Path
    page = ' '.join((Path(__file__).resolve().parents[1] / 'docs' / 'results.md')
                    .read_text().split())
    m = re.search(r"Baxter's left arm: `(--model [^`]+)` \(left_s1 peaks at ([0-9.]+) of its "
                  r"([0-9.]+) N m; the (\d+) other joints held at 0\)", page)
    assert m, 'docs/results.md no longer gives the Baxter example'
    args, peak, limit, others = shlex.split(m.group(1)), *m.groups()[1:]
    doc = json.loads(run(*args, '--json').stdout)
    by = {j['name']: j for j in doc['joints']}
    assert f"{by['left_s1']['peak_torque']:.1f}" == peak
    assert f"{by['left_s1']['effort_limit']:g}" == limit
    # left_s1 binds: it has the largest share of its limit
    assert max(by, key=lambda n: by[n]['peak_torque'] / by[n]['effort_limit']) == 'left_s1'
    assert len(doc['held']) == int(others) and set(doc['held'].values()) == {0.0}
