"""tvsl_demo as a user runs it: what --overwrite may remove, and which node it blames."""
from __future__ import annotations

import json

import pytest

from conftest import REPO

DEMO = 'tvsl_control.cli.tvsl_demo'


def run(ros, *args, timeout=240):
    proc = ros.start(DEMO, 'paper000', '--duration', '0.2', *args, cwd=str(REPO))
    text, _ = proc.communicate(timeout=timeout)
    return proc.returncode, text


@pytest.mark.timeout(3 * 240 + 60)  # three demos of up to 240 s each (pytest.ini: 300)
def test_overwrite_replaces_only_the_demos_own_outputs(ros, tmp_path):
    """--compose (the three nodes in one process: the same outputs, test_compose) keeps the
    three runs short; what is checked here is what the demo writes and removes."""
    out = tmp_path / 'mine'
    out.mkdir()
    (out / 'notes.txt').write_text('the user\'s')  # e.g. `--output .` in a checkout
    (out / 'plots').mkdir()
    (out / 'plots' / 'sketch.svg').write_text('<svg/>')
    rc, text = run(ros, '--output', str(out), '--compose')  # no demo outputs: fine
    assert rc == 0, text
    first = json.loads((out / 'report.json').read_text())
    rc, text = run(ros, '--output', str(out), '--compose')
    assert rc == 2 and 'pass --overwrite' in text and 'report.json' in text, text
    rc, text = run(ros, '--output', str(out), '--overwrite', '--compose')
    assert rc == 0, text
    assert (out / 'notes.txt').read_text() == 'the user\'s'
    assert (out / 'plots' / 'sketch.svg').exists()
    # the bag was replaced, not added to: one mcap file, and the same deterministic report
    assert len(list((out / 'bag').glob('*.mcap'))) == 1
    assert json.loads((out / 'report.json').read_text())['joints'] == first['joints']


def test_a_controller_that_exits_at_start_up_is_blamed(ros, tmp_path):
    rc, text = run(ros, '--output', str(tmp_path / 'x'), '--law', 'bogus', timeout=120)
    assert rc == 1, text
    assert 'smc_controller exited with 2' in text, text
    assert 'recorder did not subscribe' not in text
