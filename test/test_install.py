"""colcon build makes the install tree `ros2 run tvsl_control EXE` needs (ament index + lib/PKG)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = {'arm_sim', 'smc_controller', 'mcap_recorder', 'bag_play', 'itae_report',
               'tvsl_design', 'tvsl_demo', 'tvsl_study'}


@pytest.fixture(scope='module')
def install_tree(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'tvsl_control'
    ignore = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', 'out',
                                    '__pycache__', '*.mcap')
    shutil.copytree(REPO, src, ignore=ignore)
    colcon = Path(sys.executable).with_name('colcon')
    env = dict(os.environ)
    env['PATH'] = f'{colcon.parent}{os.pathsep}{env["PATH"]}'
    out = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=ws, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    return ws / 'install' / 'tvsl_control'


def ros2_run(prefix_path: str, package: str, executable: str) -> Path:
    """What `ros2 run` does: find PKG through the ament index, then <prefix>/lib/PKG/EXE."""
    for prefix in prefix_path.split(os.pathsep):
        marker = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        if marker.is_file():
            exe = Path(prefix) / 'lib' / package / executable
            if exe.is_file() and os.access(exe, os.X_OK):
                return exe
    raise FileNotFoundError(f'{package} {executable}')


# the first test of the module pays for install_tree's colcon build (up to 300 s)
@pytest.mark.timeout(300 + 60)
def test_install_tree_has_executables_marker_and_data(install_tree):
    assert EXECUTABLES <= {p.name for p in (install_tree / 'lib' / 'tvsl_control').iterdir()}
    share = install_tree / 'share' / 'tvsl_control'
    assert (share / 'package.xml').is_file()
    assert {'paper000_tvsl.yaml', 'paper001_dlsmc.yaml', 'paper001_dtsmc.yaml'} <= {
        p.name for p in (share / 'config').iterdir()}
    assert {'planar_2dof.urdf', 'scara_3dof.urdf'} <= {p.name for p in (share / 'urdf').iterdir()}


@pytest.mark.timeout(300 + 60 + 60)  # install_tree (if run alone) and its 60 s
def test_installed_executable_runs_from_the_install_tree(install_tree):
    exe = ros2_run(str(install_tree), 'tvsl_control', 'tvsl_design')
    site = next((install_tree / 'lib').glob('python3*/site-packages'))
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    env['PYTHONPATH'] = str(site)  # what sourcing install/setup.bash adds
    out = subprocess.run([str(exe), '--e0', '3.14159265,1.04719755', '--v-max', '2',
                          '--a-max', '4', '--c-f', '1,2'], env=env, cwd='/', capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert '1.1072' in out.stdout and '3.8197' in out.stdout
    # the installed package is imported, not the source tree
    probe = subprocess.run([sys.executable, '-c', 'import tvsl_control; print(tvsl_control.__file__)'],
                           env=env, cwd='/', capture_output=True, text=True)
    assert str(site) in probe.stdout


# ---------------------------------------------------------------- without a ROS install: the venv
VENV_BIN = REPO / '.venv' / 'bin'


def _venv_env() -> dict:
    """The environment of a user's shell: no PYTHONPATH naming the checkout."""
    return {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}


def test_venv_imports_this_checkout_from_anywhere(tmp_path):
    """The editable install `make venv` makes points at this checkout (not a copy elsewhere),
    so .venv/bin/<executable> and PYTHONPATH=$(CURDIR) in the Makefile name the same code."""
    out = subprocess.run([str(VENV_BIN / 'python'), '-c',
                          'import tvsl_control; print(tvsl_control.__file__)'],
                         cwd=tmp_path, env=_venv_env(), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == REPO / 'tvsl_control' / '__init__.py', (
        f'{out.stdout.strip()}: the venv does not run this checkout (make venv reinstalls it)')


@pytest.mark.parametrize('exe', sorted(EXECUTABLES))
def test_venv_executable_answers_help(exe, tmp_path):
    """Each console script of setup.py is in .venv/bin and answers --help (exit 0, usage) run
    from another directory; a node's help lists every parameter of its table, before any
    rclpy.init (no DDS participant is made: the help is printed and the process exits)."""
    from tvsl_control.core.params.tables import CONTROLLER_PARAMS, PLANT_PARAMS, RECORDER_PARAMS
    path = VENV_BIN / exe
    assert path.is_file() and os.access(path, os.X_OK), \
        f'{path} missing: `make venv` installs the package into the venv (pip install -e .)'
    out = subprocess.run([str(path), '--help'], cwd=tmp_path, env=_venv_env(),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.startswith(f'usage: {exe}'), out.stdout[:300]
    table = {'arm_sim': PLANT_PARAMS, 'smc_controller': CONTROLLER_PARAMS,
             'mcap_recorder': RECORDER_PARAMS}.get(exe, ())
    for p in table:
        assert f'\n  {p.name} ({p.kind}' in out.stdout, p.name
    assert 'DDS: ' not in out.stdout + out.stderr  # no profile loaded, no node made
