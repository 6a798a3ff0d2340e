"""The README's ROS usage as a user copies it: the command block in a working order, and every
command-line row listing every option the tool's --help has."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import REPO
from tools import readme_tables

README = readme_tables.docs_text()  # README.md and docs/*.md
TOOLS = {'itae_report': 'tvsl_control.cli.itae_report', 'tvsl_design': 'tvsl_control.cli.tvsl_design',
         'tvsl_demo': 'tvsl_control.cli.tvsl_demo', 'tvsl_study': 'tvsl_control.cli.tvsl_study',
         'bag_play': 'tvsl_control.nodes.bag_play'}


def ros_block() -> list[str]:
    m = re.search(r'### Using it from ROS 2\n\n```bash\n(.*?)```', README, re.S)
    assert m, 'README lacks the ROS 2 command block'
    return m.group(1).splitlines()


def test_the_recorder_starts_before_the_simulator():
    lines = ros_block()
    first = {exe: next(i for i, ln in enumerate(lines) if f'tvsl_control {exe}' in ln)
             for exe in ('mcap_recorder', 'smc_controller', 'arm_sim')}
    # arm_sim's first state is the motion's t = 0: whoever starts after it misses the start
    assert first['mcap_recorder'] < first['arm_sim'] and first['smc_controller'] < first['arm_sim']


@pytest.mark.parametrize('tool', sorted(TOOLS))
def test_every_cli_row_lists_every_option(tool):
    row = next((ln for ln in README.splitlines() if ln.startswith(f'| `{tool}` |')), None)
    assert row, f'no row for {tool} in the nodes table'
    text = subprocess.run([sys.executable, '-m', TOOLS[tool], '--help'], capture_output=True,
                          text=True, cwd=REPO, timeout=60).stdout
    options = set(re.findall(r'(?<![\w-])(--[a-z][\w-]*)', text)) - {'--help'}
    assert options, text
    missing = sorted(o for o in options if o not in row)
    assert not missing, f'{tool}: {missing} not in its README row'


def test_every_study_list_in_the_readme_names_every_study():
    """Each `tvsl_study {...}` the README shows lists the choices of tvsl_study --help."""
    text = subprocess.run([sys.executable, '-m', TOOLS['tvsl_study'], '--help'],
                          capture_output=True, text=True, cwd=REPO, timeout=60).stdout
    choices = re.search(r'\{([a-z,-]+)\}', text).group(1)
    shown = re.findall(r'tvsl_study \{([a-z,-]+)\}', README)
    assert len(shown) >= 2, shown
    assert all(s == choices for s in shown), (choices, shown)
