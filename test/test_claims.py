"""README behaviours no other test held (issue 14): each test fails if the behaviour changes.

Process tests run the real smc_controller over DDS on loopback (the `ros` fixture); the test
process is the fake plant (`Probe` of test_nodes).
"""
from __future__ import annotations

import ast
import math
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from tvsl_control.bag.from_run import write_run_bag
from tvsl_control.bag.reader import BagError, read_bag
from tvsl_control.cli.itae_report import PLOT_FILES
from tvsl_control.core.params.tables import build_law
from tvsl_control.core.sim.scenario import load_scenario

from conftest import REPO
from test_nodes import PAPER000, Probe, joint_state, publish_until_answered, wait_until
from test_reliability import diag_values
from tools import readme_tables

CTL = 'tvsl_control.nodes.smc_controller'
MS = 1_000_000
T = 0.002


@pytest.fixture
def plant(ros):
    """A controller (paper 000, discrete TVSL, no state timeout) and this process as its
    plant: (publisher, commands, diagnostics, ask, controller process, law values)."""
    probe = Probe()
    commands = probe.collect(Float64MultiArray, 'effort_controller/commands')
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    pub = probe.node.create_publisher(JointState, 'joint_states', QoSProfile(depth=10))
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'use_sim_time:=false',
                    '-p', 'law:=tvsl_discrete', '-p', 'state_timeout:=1000000')

    def ask(msg):
        """The controller's answer to `msg` (re-sent every 0.2 s until answered, as arm_sim)."""
        return np.array(commands[publish_until_answered(pub, commands, msg)][1].data)

    values = {**load_scenario(PAPER000).controller, 'law': 'tvsl_discrete'}
    yield pub, commands, diags, ask, ctl, values
    probe.close()


def _state(k, q, dq, effort=None):
    m = joint_state(k * 2 * MS, ('joint1', 'joint2'), q, dq)
    if effort is not None:
        m.effort = [float(x) for x in effort]
    return m


def test_nonfinite_effort_is_answered_with_the_laws_own_torque(plant, ros):
    """README: non-finite `effort` in joint_states is not a reason to drop; the discrete TVSL
    then takes its own last torque as the applied one (applied=None in the core law). Fails if
    the state were dropped (no answer), or the NaN fed to the observer (a NaN law output, then
    the last safe command instead of the law's)."""
    _, _, diags, ask, ctl, values = plant
    sc = load_scenario(PAPER000)
    q, dq = np.array(sc.plant['initial_positions']), np.zeros(2)
    law = build_law(values)
    law.start(0.0, q, dq)
    rng = np.random.default_rng(3)
    u_prev = None
    for k in range(8):
        effort = u_prev if k != 4 else [math.nan, math.inf]
        applied = None if (u_prev is None or k == 4) else u_prev
        want = law.step(k * T, q, dq, applied).u
        got = ask(_state(k, q, dq, effort))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        u_prev = got
        q, dq = q + T * dq, dq + rng.normal(0.0, 0.05, 2)
    out = ros.stop(ctl)
    assert 'answered 8 states' in out and 'dropped none' in out, out
    assert '0 non-finite law outputs replaced' in out, out


def test_stamp_gap_is_counted_diagnostics_warn_then_ok_and_warnings_throttled(plant, ros):
    """README: a stamp gap is counted (`stamp gaps`), /diagnostics is WARN for the report after
    a drop or a gap and OK again once a report passes without one; a dropped-state warning is
    logged at most once per 2 s: 25 bad states in ~0.5 s and one 1.2 s after the first, one
    line (on a quiet host); one more bad state 2 s after all of them, a second. The windows
    come from the run: the controller's depth-1 reader keeps only the newest state, so a
    stalled controller counts fewer of the burst (the count it reached is the one checked), and
    a bad state that reaches it 2 s after the last logged one is logged, as it should be."""
    pub, _, diags, ask, ctl, _ = plant
    q, dq = np.array([0.5, 0.2]), np.zeros(2)
    for k in (0, 1, 2, 5, 6):              # 2 -> 5: a gap of 3 periods
        ask(_state(k, q, dq))
    wait_until(lambda: diags and diag_values(diags[-1][1])['stamp gaps'] == '1', 10.0,
               'the gap in /diagnostics')
    n = len(diags)
    first = diag_values(diags[-1][1])
    if first['level'] != DiagnosticStatus.WARN:   # the gap fell just after a report was made
        wait_until(lambda: len(diags) > n, 5.0, 'the next report')
        first = diag_values(diags[-1][1])
    assert first['level'] == DiagnosticStatus.WARN and 'stamp gap' in first['message'], first
    n = len(diags)
    wait_until(lambda: len(diags) > n, 5.0, 'a report without news')
    assert diag_values(diags[-1][1])['level'] == DiagnosticStatus.OK, diag_values(diags[-1][1])
    # 25 bad states within ~0.5 s, a 26th 1.2 s after the first (within the throttle period:
    # a period of half of it logs it), then a good state: its answer comes after the
    # controller took each bad state before it (or its depth-1 reader let a newer one replace
    # it, by design), so the drops it counted are final once a report includes that answer
    bad = _state(7, [math.nan, 0.0], dq)
    t_first = time.monotonic()
    for _ in range(25):
        pub.publish(bad)
        time.sleep(0.02)
    while time.monotonic() < t_first + 1.2:
        time.sleep(0.02)
    pub.publish(bad)
    time.sleep(0.1)              # taken before the good state replaces it (if not: counted 25)
    ask(_state(7, q, dq))
    fenced = time.time()         # system time, as the throttle's and the log's: after every drop
    wait_until(lambda: diag_values(diags[-1][1]).get('answered') == '6', 10.0,
               'a report with the answer after the bad states')
    counted = int(diag_values(diags[-1][1])['dropped'])
    assert 1 <= counted <= 26, counted
    while time.time() < fenced + 2.0:   # more than the throttle period after every drop
        time.sleep(0.05)
    pub.publish(_state(8, [math.nan, 0.0], dq))
    wait_until(lambda: diag_values(diags[-1][1]).get('dropped') == str(counted + 1), 10.0,
               'the last drop')
    d = diag_values(diags[-1][1])
    assert d['level'] in (DiagnosticStatus.WARN, DiagnosticStatus.OK)
    out = ros.stop(ctl)
    lines = [ln for ln in out.splitlines() if 'dropped joint_states: non-finite' in ln]
    # the rule, from the log's own stamps: the first drop logged, no two lines within 2 s
    # (the 26th logged 1.2 s after the first: a throttle of half the period), the last drop
    # (2 s after every earlier one) logged. On a quiet host that is exactly two lines: the
    # first 26 reached the controller within 2 s, so one of them; a stalled controller that
    # got them over more than 2 s logs one more, 2 s on
    stamps = [float(re.search(r'\] \[(\d+\.\d+)\] \[', ln)[1]) for ln in lines]
    print(f'{counted} of 26 bad states counted; warnings at', stamps)
    assert '(1 dropped so far)' in lines[0], lines
    assert f'({counted + 1} dropped so far)' in lines[-1], lines
    assert all(b - a >= 2.0 for a, b in zip(stamps, stamps[1:])), stamps
    assert stamps[-1] >= fenced + 2.0, (stamps, fenced)
    assert len([ln for ln in out.splitlines() if 'joint_states stamps advanced by' in ln]) == 1


def _small_bag(path: Path, duration=0.1) -> Path:
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    write_run_bag(path, sc.simulate(duration=duration), ['joint1', 'joint2'])
    return path


def test_metadata_cannot_point_the_reader_outside_the_bag(tmp_path):
    """README: the reader takes only the base name of metadata.yaml's relative_file_paths, so
    `../` in it cannot make it read a file outside the bag directory."""
    outside = _small_bag(tmp_path / 'outside', duration=0.3)   # 151 states: a different bag
    bag = _small_bag(tmp_path / 'bag')                         # 51 states
    (outside_file,) = outside.glob('*.mcap')
    shutil.move(str(outside_file), tmp_path / outside_file.name)
    meta = bag / 'metadata.yaml'
    doc = yaml.safe_load(meta.read_text())
    doc['rosbag2_bagfile_information']['relative_file_paths'] = [f'../{outside_file.name}']
    meta.write_text(yaml.safe_dump(doc))
    with read_bag(bag) as b:
        assert all(Path(f).parent == bag for f in b.files), b.files
        assert len(b.joint_states('/joint_states')) == 51
    for f in bag.glob('*.mcap'):
        f.unlink()
    with pytest.raises(BagError, match='no .mcap file in the bag directory'):
        read_bag(bag)


def test_plot_dir_symlinks_are_refused_and_replaced_not_followed(tmp_path):
    """README: a (dangling) symlink at one of `--plot DIR`'s fixed names counts as existing:
    refused (exit 2, nothing written) without --overwrite, replaced (not followed) with it."""
    bag = _small_bag(tmp_path / 'bag')
    plots, outside = tmp_path / 'plots', tmp_path / 'outside'
    plots.mkdir()
    outside.mkdir()
    name = sorted(PLOT_FILES)[0]
    (plots / name).symlink_to(outside / 'victim.png')        # dangling
    run = lambda *a: subprocess.run([sys.executable, '-m', 'tvsl_control.cli.itae_report',
                                     str(bag), '--plot', str(plots), *a],
                                    capture_output=True, text=True, cwd=str(REPO))
    refused = run()
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused
    assert name in refused.stderr and sorted(p.name for p in plots.iterdir()) == [name]
    assert not (outside / 'victim.png').exists()
    done = run('--overwrite')
    assert done.returncode == 0, done.stderr
    assert not (plots / name).is_symlink() and (plots / name).stat().st_size > 1000
    assert list(outside.iterdir()) == []


def test_soak_refuses_an_existing_output(tmp_path):
    """README: soak refuses an existing output unless --overwrite (exit 2, one line, the
    directory untouched)."""
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'keep.txt').write_text('mine')
    r = subprocess.run([sys.executable, '-m', 'tools.soak', '--duration', '1',
                        '--output', str(out)], capture_output=True, text=True, cwd=str(REPO),
                       timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.strip() == f'soak: {out} exists; pass --overwrite to replace it'
    assert [p.name for p in out.iterdir()] == ['keep.txt'] and (out / 'keep.txt').read_text() == 'mine'


def test_demo_refuses_to_replace_its_own_outputs_without_overwrite(tmp_path):
    """README: tvsl_demo refuses an output directory holding one of its own outputs unless
    --overwrite (exit 2, one line naming it, nothing touched); other files are not its own
    (test_demo_cli: --overwrite replaces only those)."""
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'nodes.log').write_text('an earlier run')
    (out / 'keep.txt').write_text('mine')
    r = subprocess.run([sys.executable, '-m', 'tvsl_control.cli.tvsl_demo', 'paper000',
                        '--output', str(out)], capture_output=True, text=True, cwd=str(REPO),
                       timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.strip() == (f"tvsl_demo: {out / 'nodes.log'} exist(s); pass --overwrite "
                                "to replace the demo's own outputs")
    assert sorted(p.name for p in out.iterdir()) == ['keep.txt', 'nodes.log']
    assert (out / 'nodes.log').read_text() == 'an earlier run'


#: The messages the README's reliability section quotes (the parts around a '...' elision
#: separately) and the test that asserts each of them in the real output.
QUOTED = {
    "'smc_controler' is not 'smc_controller' -- a typo?":
        'test_params_files.py::test_a_file_without_a_section_for_the_node_is_said',
    'sample_time = 0.002 s is not below T_max = 0.00123 s of eq. (34)':
        'test_reliability.py::test_parameter_refusals_name_the_rule',
    '1 - h T': 'test_reliability.py::test_parameter_refusals_name_the_rule',
    'has 2 values, expected 1 or one per joint (3)':
        'test_reliability.py::test_parameter_refusals_name_the_rule',
    'must be one of: zero, hold': 'test_reliability.py::test_parameter_refusals_name_the_rule',
    "Wrong parameter type, expected 'Type.INTEGER'":
        'test_reliability.py::test_parameter_refusals_name_the_rule',
    "parameter error: sample_time: expected double, got string 'fast'":
        'test_reliability.py::test_parameter_refusals_name_the_rule',
    'Failed to parse global arguments': 'test_reliability.py::test_parameter_refusals_name_the_rule',
    "unknown parameter 'tvsl.gama' (did you mean 'tvsl.gamma'?)":
        'test_nodes.py::test_typo_in_a_params_file_exits_2_naming_it',
    'empty or truncated to nothing (0 bytes)':
        'test_reliability.py::test_corrupt_truncated_and_empty_bags',
    'not an MCAP file (bad magic)': 'test_reliability.py::test_corrupt_truncated_and_empty_bags',
    'corrupt chunk at byte': 'test_reliability.py::test_corrupt_truncated_and_empty_bags',
    '(CRC mismatch)': 'test_reliability.py::test_corrupt_truncated_and_empty_bags',
    'no .mcap file in the bag directory':
        'test_reliability.py::test_corrupt_truncated_and_empty_bags',
    'no joint_states for 0.05 s: published zero torque':
        'test_reliability.py::test_controller_drops_bad_states_reports_saturation_and_stops_'
        'on_stale_states',
    'simulation diverged, stopping': 'test_reliability.py::test_nonfinite_plant_state_stops_'
                                     'the_sim_with_a_message',
    'non-finite state at t = 0.012000 s': 'test_reliability.py::test_nonfinite_plant_state_'
                                          'stops_the_sim_with_a_message',
    'joint3 reached its upper limit 1 m':
        'test_nodes.py::test_bad_commands_are_dropped_and_a_joint_rests_on_its_end_stop',
    're-sending it': 'test_reliability.py::test_lockstep_pipeline_survives_killed_recorder_'
                     'and_controller',
    'saturated steps: joint1': 'test_reliability.py::test_controller_drops_bad_states_reports_'
                               'saturation_and_stops_on_stale_states',
}


def _code_strings(where: str) -> list[str]:
    """The string literals of test function `file::name` (a name prefix is enough) that its
    code uses: not its docstring, not a comment, not an argument of print() (adjacent
    literals come joined, as Python joins them; an f-string gives its literal parts)."""
    file, name = where.split('::')
    tree = ast.parse((REPO / 'test' / file).read_text())
    (fn,) = [f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name.startswith(name)]
    body = fn.body[1:] if ast.get_docstring(fn) is not None else fn.body
    printed = {id(a) for node in ast.walk(fn) if isinstance(node, ast.Call)
               and isinstance(node.func, ast.Name) and node.func.id == 'print'
               for arg in node.args for a in ast.walk(arg)}
    return [node.value for stmt in body for node in ast.walk(stmt)
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
            and id(node) not in printed]


def test_every_message_the_readme_quotes_is_asserted_by_a_test():
    """Each message the README quotes is in the README as listed here, and the test named for
    it holds it: a string literal of its code has the message (as a string, or a regular
    expression whose escapes, removed, give it), so that test fails if the message changes.
    A docstring or a comment that quotes the message does not count."""
    readme = readme_tables.docs_text()
    section = readme_tables.section(readme, 'reliability')
    assert section is not None and [q for q in QUOTED if q not in section] == []
    unheld = []
    for q, where in QUOTED.items():
        held = False
        for lit in _code_strings(where):
            flat = re.sub(r'\\d\*', '', lit)  # a regex's digits (0.00123\d*) dropped
            flat = re.sub(r'\\(.)', r'\1', flat)
            held = held or q in lit or q in flat
        if not held:
            unheld.append((q, where))
    assert unheld == []


def test_hold_torque_stays_within_effort_limits(ros):
    """README: timeout_action 'hold' applies C dq + G - D (2 w dq + w^2 (q - q_hold)) from the
    arm's model, within `effort_limits`. Paper 000's arm at its initial state needs more than
    the 2 N m limit set here against gravity, so the hold saturates: every applied torque
    (joint_states.effort) after the timeout is within +-2 N m and the limit is reached."""
    from tvsl_control.core.dynamics.load import load_model
    q0 = np.array(load_scenario(PAPER000).plant['initial_positions'])
    assert np.abs(load_model('planar_2dof').gravity(q0)).max() > 2.5   # the limit binds
    probe = Probe()
    states = probe.collect(JointState, 'joint_states')
    pub = probe.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                      QoSProfile(depth=10))
    probe.start()
    try:
        sim = ros.start('tvsl_control.nodes.arm_sim', '--ros-args', '--params-file', PAPER000,
                        '-p', 'lockstep:=false', '-p', 'publish_clock:=false',
                        '-p', 'duration:=0.0', '-p', 'command_timeout:=25',
                        '-p', 'timeout_action:=hold', '-p', 'effort_limits:=[2.0]')
        wait_until(lambda: states and pub.get_subscription_count() > 0, 30.0, 'arm_sim')
        pub.publish(Float64MultiArray(data=[0.0, 0.0]))    # one command, then silence
        wait_until(lambda: any(m.effort and np.any(m.effort) for _, m in states), 30.0,
                   'the hold torque')
        n = len(states)
        wait_until(lambda: len(states) > n + 100, 30.0, '100 states held')
        out = ros.stop(sim, signal.SIGTERM)
    finally:
        probe.close()
    assert 'applying the hold torque' in out, out
    u = np.array([m.effort for _, m in states if m.effort])
    assert np.all(np.abs(u) <= 2.0), np.abs(u).max()
    assert np.isclose(np.abs(u).max(), 2.0, rtol=0, atol=1e-12)


HUNG_TEARDOWN = '''
import sys
from rclpy.node import Node
from tvsl_control.nodes import parameters


class Done(Node):
    """Its work done at once; its DDS teardown then never returns, holding the GIL in C (as
    rmw_destroy_node once did: no bytecode runs, so no Python handler, SIGINT's included)."""
    done = True

    def __init__(self):
        super().__init__('hung_teardown')

    def begin(self):
        pass

    def finish(self):
        print('finished', flush=True)
        return 0

    def destroy_node(self):
        sum(range(10 ** 13))   # hours in one C call


parameters.TEARDOWN_TIMEOUT = float(sys.argv[1])
sys.exit(parameters.run_node('hung_teardown', Done))
'''


def test_a_node_whose_dds_teardown_hangs_exits_1_with_its_stacks(tmp_path, domain_id):
    """README (Faults): a node whose teardown (destroy_node, rclpy.shutdown) blocks inside a C
    call with the GIL held -- once seen in rmw_destroy_node -- prints its threads' stacks and
    exits 1 after TEARDOWN_TIMEOUT (10 s; 1 s here), instead of hanging deaf to SIGINT."""
    from conftest import ros_env
    script = tmp_path / 'hung_teardown.py'
    script.write_text(HUNG_TEARDOWN)
    start = time.monotonic()
    proc = subprocess.run([sys.executable, str(script), '1.0'], env=ros_env(domain_id),
                          capture_output=True, text=True, timeout=60)
    took = time.monotonic() - start
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    assert 'finished' in proc.stdout
    assert 'Timeout (0:00:01)!' in proc.stderr and 'destroy_node' in proc.stderr, proc.stderr
    assert took < 30.0, took   # the watchdog, not the 60 s timeout (start-up is ~1-3 s)
