"""What the command-line tools put on the screen: itae_report into a pipe its reader closed
(``| head``), its table with long joint names, and tvsl_demo's line on law (5)'s FAIL verdicts.
Each tool runs as its own process, as a shell starts it."""
from __future__ import annotations

import json
import re
import subprocess
import sys

from tvsl_control.bag.from_run import write_run_bag
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO

REPORT = [sys.executable, '-m', 'tvsl_control.cli.itae_report']
LONG = ('l_gripper_l_finger_joint', 'shoulder_lift_joint')


def _bag(path, names=('joint1', 'joint2'), duration=0.2):
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    write_run_bag(path, sc.simulate(duration=duration), list(names))
    return path


def test_a_closed_pipe_ends_the_output_quietly_and_the_json_is_written(tmp_path):
    """The reader of stdout is gone before the first line (``| head`` after it had its lines):
    no BrokenPipeError traceback ('Exception ignored ... BrokenPipeError', exit 120, before),
    exit 0, and the --json FILE asked for is still written."""
    bag = _bag(tmp_path / 'bag')
    out = tmp_path / 'r.json'
    proc = subprocess.Popen(REPORT + [str(bag), '--json', str(out), '--c-f', '1,2',
                                      '--v-max', '2', '--a-max', '4'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader went away
    err = proc.stderr.read()
    rc = proc.wait(timeout=120)
    assert rc == 0 and 'BrokenPipe' not in err and 'Traceback' not in err, (rc, err)
    assert [j['name'] for j in json.loads(out.read_text())['joints']] == ['joint1', 'joint2']
    # and with a real `| head -1`: the first line, quietly
    sh = subprocess.run(f'{sys.executable} -m tvsl_control.cli.itae_report {bag} | head -1',
                        shell=True, capture_output=True, text=True, timeout=120)
    assert sh.stdout.startswith('motion 1 of 1') and sh.stderr == '', sh


def test_report_columns_fit_long_joint_names(tmp_path):
    """URDF names longer than the old 10-character column pushed every number of their row to
    the right: each column now ends where its heading does, whatever the names."""
    bag = _bag(tmp_path / 'bag', names=LONG)
    text = subprocess.run(REPORT + [str(bag), '--v-max', '2', '--a-max', '4', '--c-f', '1,2'],
                          capture_output=True, text=True, timeout=120, check=True).stdout
    lines = text.splitlines()
    head = next(ln for ln in lines if ln.startswith('joint '))
    rows = [ln for ln in lines if ln.startswith(LONG)]
    assert len(rows) == 2, text
    ends = [head.index(h) + len(h) for h in ('ITAE', 'eq.(12)', 'ratio', 'rise')]
    for row in rows:
        fields = [(m.group(), m.end()) for m in re.finditer(r'\S+', row)]
        assert fields[0][0] in LONG
        assert [fields[k][1] for k in (1, 2, 3, 7)] == ends, (row, head)


def test_demo_says_law_5s_fail_verdicts_are_the_expected_finding(ros, tmp_path):
    """make demo's first run (paper000, law (5) as printed, sampled at 2 ms) shows FAIL for
    joint 2; one line says that this is paper 000's finding. The discrete law's run (no FAIL)
    has no such line. 0.6 s is enough for joint 2's acceleration verdict (measured: 4.82 of
    a_max 4)."""
    def demo(*args):
        proc = ros.start('tvsl_control.cli.tvsl_demo', 'paper000', '--duration', '0.6',
                         '--compose', '--overwrite', '--output', str(tmp_path / 'out'), *args,
                         cwd=str(REPO))
        text, _ = proc.communicate(timeout=240)
        assert proc.returncode == 0, text
        return text
    text = demo()
    row = next(ln for ln in text.splitlines() if ln.startswith('joint2 '))
    assert row.endswith('ok FAIL ok'), row
    notes = [ln for ln in text.splitlines() if ln.startswith('note: ')]
    assert len(notes) == 1, text
    assert notes[0].startswith('note: joint2: max|dde| above a_max -- the expected finding: '
                               'law (5) as printed is a continuous-time law, sampled at '
                               'T = 2 ms'), notes
    text = demo('--law', 'tvsl_discrete')
    assert 'FAIL' not in text and 'note: ' not in text, text


if __name__ == '__main__':
    import pytest
    sys.exit(pytest.main([__file__, '-q']))
