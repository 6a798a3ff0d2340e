"""README.md's and docs/architecture.md's prose figures, read from the pages and held against
what they describe (issue 27: a printed number is generated, asserted, or removed)."""
from __future__ import annotations

import inspect
import re
from pathlib import Path

import yaml

from tvsl_control.core.dynamics.load import load_model

ROOT = Path(__file__).resolve().parents[1]


def _words(page: str) -> str:
    return ' '.join((ROOT / page).read_text().split())


def _find(page: str, pattern: str) -> tuple:
    m = re.search(pattern, _words(page))
    assert m, (page, pattern)
    return m.groups()


def test_readme_names_the_demos_sample_time_and_the_soaks_length():
    (ms,) = _find('README.md', r'law \(5\) as printed, sampled at (\d+) ms, chatters')
    config = yaml.safe_load((ROOT / 'config' / 'paper000_tvsl.yaml').read_text())
    assert {c['ros__parameters']['sample_time'] for c in config.values()} == {int(ms) * 1e-3}
    (minutes,) = _find('README.md', r'`make soak` runs the pipeline for (\d+) simulated minutes')
    soak = re.search(r'^soak:.*?\n\t(.*?)\n\n', (ROOT / 'Makefile').read_text(), re.S | re.M)[1]
    assert f'--duration {int(minutes) * 60} ' in soak


def test_readme_names_the_benchmarks_report_bag():
    """'the report on a 1-hour bag': the bag `make bench` writes for its itae_report rows."""
    import inspect

    from benchmarks import bag_figures, bagfile
    (hours,) = _find('README.md', r'the report on a (\d+)-hour bag')
    full = int(hours) * 3600.0
    assert inspect.signature(bagfile.write_pipeline_bag).parameters['duration'].default == full
    assert f'duration = 360.0 if ctx.quick else {full}' in \
        inspect.getsource(bag_figures.itae_report_figure)


def test_architecture_model_scale_of_an_arm_model():
    (one,) = _find('docs/architecture.md', r'the ModelScale of the estimate; all (\d+) for an '
                                           r'ArmModel')
    scale = load_model('planar_2dof').scale
    values = [getattr(scale, f) for f in scale.__dataclass_fields__]
    assert values and all(v == float(one) for v in values), scale


def test_architecture_module_length_rule_holds():
    """'A module past ~600 lines holds two concepts: split it along them.': no module of the
    package is past it."""
    (limit,) = _find('docs/architecture.md', r'A module past ~(\d+) lines holds two concepts')
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / 'tvsl_control').rglob('*.py')
            if (n := len(p.read_text().splitlines())) > int(limit)}
    assert not long, long


def test_readme_names_the_real_time_rate_of_the_benchmarks():
    """'`make bench`: ... DDS lockstep and 1 kHz': the real-time figure's cells."""
    from benchmarks import dds_realtime
    (khz,) = _find('README.md', r'DDS lockstep and (\d+) kHz, the report on')
    rates = {kind[1] for kind in dds_realtime.REALTIME_KINDS}
    assert max(rates) == int(khz) * 1000.0  # the headline rate (500 Hz is its comparison)


def test_the_state_subscription_keeps_the_newest_state():
    """'keep-last 1: it answers the newest it has' (results.md) and 'its keep-last-1
    `joint_states` subscription' (user-guide.md): smc_controller's state QoS."""
    from rclpy.qos import HistoryPolicy

    from tvsl_control.nodes.executor import state_qos
    (a,) = _find('docs/results.md', r'only some of the states \(keep-last (\d+): it answers the '
                                    r'newest it has\)')
    (b,) = _find('docs/user-guide.md', r'the controller keeps its keep-last-(\d+) `joint_states` '
                                       r'subscription')
    qos = state_qos()
    assert qos.history == HistoryPolicy.KEEP_LAST and qos.depth == int(a) == int(b)


def test_the_builtin_arms_have_no_torque_limit():
    """'The builtin arms' URDFs have no torque limit (`effort="0"`)': every builtin URDF's
    joints say so, and the model reads it as no limit."""
    (effort,) = _find('docs/user-guide.md', r"The builtin arms' URDFs have no torque limit "
                                            r'\(`effort="(\d+)"`\)')
    urdfs = sorted((ROOT / 'tvsl_control' / 'urdf').glob('*.urdf'))
    assert urdfs
    for path in urdfs:
        efforts = re.findall(r'<limit [^>]*effort="([^"]*)"', path.read_text())
        assert efforts and set(efforts) == {effort}, (path.name, efforts)
        import numpy as np
        assert not np.isfinite(load_model(path.stem).effort_limits).any(), path.name


def test_the_hardware_configs_boundary_layer_example():
    """'a boundary layer `tvsl.boundary`, e.g. 0.05 rad/s': what config/hardware.yaml sets."""
    (boundary,) = _find('docs/user-guide.md', r'with a boundary layer `tvsl\.boundary`, e\.g\. '
                                              r'([0-9.]+) rad/s')
    config = yaml.safe_load((ROOT / 'config' / 'hardware.yaml').read_text())
    assert config['smc_controller']['ros__parameters']['tvsl']['boundary'] == [float(boundary)]


def test_the_real_time_paragraph_names_the_delay_test_runs():
    """results.md: 'In real time with `command_timing: next_period` and the controller's
    `command_delay: 1`': the real-time run of test_delay_nodes.py."""
    (d,) = _find('docs/results.md', r"In real time with `command_timing: next_period` and the "
                                    r"controller's `command_delay: (\d+)`")
    source = (ROOT / 'test' / 'test_delay_nodes.py').read_text()
    assert f"_real_time_motion(ros, _collect_and_start(probe), 'next_period', {int(d)})" in source


def test_locked_joints_start_at_0_or_the_nearer_limit():
    """user-guide.md: the joints outside `joints` are locked 'until one is seen, at 0 or the
    nearer limit': Panda's arm as `joints`, its fingers (limits [0, 0.04]) and, with joint 4
    locked too, joint 4 (limits [-3.0718, -0.0698]: 0 is outside, the nearer is the upper)."""
    import numpy as np

    from tvsl_control.core.dynamics.joint_view import JointView
    (zero,) = _find('docs/user-guide.md', r'until one is seen, at (\d+) or the nearer limit\)')
    panda = load_model('example-robot-data/panda_description/urdf/panda.urdf')
    arm = [f'panda_joint{i}' for i in (1, 2, 3, 5, 6, 7)]
    view = JointView(panda, None, arm)
    locked = [panda.joint_names.index(n) for n in view.locked_names]
    lo, hi = panda.position_lower[locked], panda.position_upper[locked]
    want = np.where(lo > float(zero), lo, np.where(hi < float(zero), hi, float(zero)))
    assert np.array_equal(view.locked_positions, want)
    assert 'panda_joint4' in view.locked_names and \
        view.locked_positions[list(view.locked_names).index('panda_joint4')] == \
        panda.position_upper[panda.joint_names.index('panda_joint4')]


def test_a_trajectorys_first_time_may_be_0_not_less():
    """user-guide.md: 'Points: `time_from_start` strictly increasing (and >= 0)'."""
    import pytest

    from tvsl_control.core.control.trajectory import TrajectoryError, waypoints
    (low,) = _find('docs/user-guide.md', r'`time_from_start` strictly increasing \(and >= (\d+)\)')
    t0 = float(low)
    point = lambda t, q: (t, [q], [], [], [])
    assert waypoints(['j'], ['j'], [point(t0, 0.0), point(t0 + 1.0, 1.0)]).times[0] == t0
    with pytest.raises(TrajectoryError, match='>= 0'):
        waypoints(['j'], ['j'], [point(t0 - 1e-9, 0.0), point(t0 + 1.0, 1.0)])


def test_continuous_joints_two_coordinates_and_the_short_way_round():
    """user-guide.md: a continuous joint is Pinocchio's unbounded revolute joint, 'nq = 2',
    and the controller takes its error 'wrapped to [-pi, pi)'."""
    import math

    import numpy as np
    import pinocchio as pin

    from tvsl_control.core.dynamics.urdf_arm import wrap_near
    (nq,) = _find('docs/user-guide.md', r"unbounded revolute joint, configuration \(cos, sin\), "
                                        r'nq = (\d+)\)')
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRUBX(), pin.SE3.Identity(), 'wheel')
    assert model.joints[j].nq == int(nq) and model.joints[j].nv == 1
    lo, hi = _find('docs/user-guide.md', r'the error of a continuous joint the short way round, '
                                         r'wrapped to \[(-?pi), (pi)\)')
    assert (lo, hi) == ('-pi', 'pi')
    mask = np.array([True])
    for e in (-math.pi, -1.0, 0.0, 3.0, math.pi, 7.0, -7.0):
        w = wrap_near(np.array([e]), np.array([0.0]), mask)[0]
        assert -math.pi <= w < math.pi and math.isclose(math.remainder(w - e, 2 * math.pi), 0.0,
                                                        abs_tol=1e-12), (e, w)
    assert wrap_near(np.array([math.pi]), np.array([0.0]), mask)[0] == -math.pi  # [-pi, pi)


def test_the_sample_time_example_is_the_rates_period():
    """user-guide.md: '1 / `update_rate`, e.g. 0.002 for 500 Hz'."""
    period, rate = _find('docs/user-guide.md', r'\(1 / `update_rate`, e\.g\. ([0-9.]+) for (\d+) '
                                               r'Hz\)')
    assert float(period) == 1.0 / int(rate)


def test_the_report_counts_motions_from_1():
    """user-guide.md: '`--motion N` (1-based)': itae_report's option and its bound."""
    import inspect

    from tvsl_control.cli import itae_report
    (base,) = _find('docs/user-guide.md', r'`--motion N` \((\d+)-based\) reports and plots')
    source = inspect.getsource(itae_report)
    assert f'({base}-based)' in source and f'if not {base} <= args.motion <= len(motions):' \
        in source


def test_results_window_sample_time_and_the_urdf_arms_joints():
    """results.md: 'max|dde| = mean over 20 ms windows' (the report's window), 'law (5)
    sampled at 2 ms' (the landscape study's scenario), 'a 7-joint URDF arm (xArm7)' and 'On
    the 7-joint arm' (the delay study's URDF arm)."""
    from tvsl_control.core.sim import metrics
    from tvsl_control.studies import delay, landscape
    from tvsl_control.studies.common import scenario
    (window,) = _find('docs/results.md', r'max\|dde\| = mean over (\d+) ms windows')
    assert int(window) * 1e-3 == metrics.ACCELERATION_WINDOW
    (ms,) = _find('docs/results.md', r'law \(5\) sampled at (\d+) ms lies up to')
    assert "scenario('paper000')" in inspect.getsource(landscape.run)
    assert scenario('paper000').controller['sample_time'] == int(ms) * 1e-3
    n1, = _find('docs/results.md', r'### The delay envelope on a (\d+)-joint URDF arm \(xArm7\)')
    n2, = _find('docs/results.md', r'On the (\d+)-joint arm the discrete TVSL with its defaults')
    xarm = scenario(delay.URDF_ARM)
    model = load_model(xarm.controller["model"])
    assert int(n1) == int(n2) == len(xarm.controller["target_positions"]) == model.n


def test_the_demos_first_report_verdicts_for_joint_2():
    """README: 'The first run's report shows `ok FAIL FAIL` for joint 2' (law (5) as printed,
    paper 000 over the file's duration: the lockstep nodes run the in-process loop's run,
    test_nodes): the report's verdicts (velocity, acceleration, monotone) of that run."""
    import numpy as np

    from tvsl_control.core.sim.scenario import load_scenario
    from tvsl_control.report import Limits, report
    (verdicts,) = _find('README.md', r"The first run's report shows `((?:ok|FAIL) (?:ok|FAIL) "
                                     r"(?:ok|FAIL))` for joint 2: law \(5\) as printed")
    sc = load_scenario('paper000')
    c = sc.controller
    assert c['law'] == 'tvsl'  # the demo's first run: the file's law
    config = yaml.safe_load((ROOT / 'config' / 'paper000_tvsl.yaml').read_text())
    import dataclasses
    r = sc.simulate(duration=config['arm_sim']['ros__parameters']['duration'])
    n = len(c['target_positions'])
    r = dataclasses.replace(r, names=tuple(f'joint{i + 1}' for i in range(n)))
    limits = Limits(np.broadcast_to(np.asarray(c['tvsl.v_max'], float), n),
                    np.broadcast_to(np.asarray(c['tvsl.a_max'], float), n),
                    np.broadcast_to(np.asarray(c['tvsl.c_f'], float), n))
    j2 = report(r, limits)['joints'][1]
    got = ' '.join('ok' if j2[k] else 'FAIL' for k in ('velocity_ok', 'acceleration_ok',
                                                      'monotone'))
    assert got == verdicts


def test_the_arm_is_braked_until_the_first_command():
    """user-guide.md: before its first command 'the arm is braked (the state does not move,
    `effort` 0)': a Plant stepped without commands, under gravity."""
    import numpy as np

    from tvsl_control.core.sim.plant import Plant
    (effort,) = _find('docs/user-guide.md', r'the arm is braked \(the state does not move, '
                                            r'`effort` (\d+)\)')
    model = load_model('planar_2dof')
    q0 = np.array([0.3, -0.2])
    plant = Plant(model, 0.002, q0)
    for _ in range(5):
        plant.advance()
    assert np.array_equal(plant.q, q0) and not plant.dq.any()
    assert np.array_equal(plant.effort, np.full(model.n, float(effort)))


SPELLED = {'one': 1, 'two': 2, 'three': 3, 'four': 4, 'five': 5, 'six': 6, 'seven': 7,
           'Seven': 7}


def test_the_counts_the_pages_spell_out():
    """Counts written as words: each against what it counts."""
    from tvsl_control.nodes import compose
    from tvsl_control.studies import delay
    from tvsl_control.studies.common import scenario
    (nodes, names) = _find('README.md', r'runs paper 000\'s example through the (\w+) real nodes '
                                        r'\(([^)]*)\)')
    listed = re.findall(r'`(\w+)`', names)
    assert SPELLED[nodes] == len(listed) == len(compose.ROLES)
    assert set(listed) == set(compose.NAMES.values())
    # the user guide's demos: the SCARA's trajectories, the xArm7's waypoints, Panda's joints
    traj = yaml.safe_load((ROOT / 'config' / 'paper001_dtsmc_trajectories.yaml').read_text())
    (n_traj,) = _find('docs/user-guide.md', r'\(config/paper001_dtsmc_trajectories\.yaml\) sends '
                                            r'(\w+) trajectories')
    assert len(traj['tvsl_demo']['ros__parameters']['trajectories']) == SPELLED[n_traj]
    way = yaml.safe_load((ROOT / 'config' / 'xarm7_waypoints.yaml').read_text())
    (n_way,) = _find('docs/user-guide.md', r'one through (\w+) waypoints to the xArm7')
    (name,) = way['tvsl_demo']['ros__parameters']['trajectories']
    assert len(way['tvsl_demo']['ros__parameters'][name]['time_from_start']) == SPELLED[n_way]
    panda = yaml.safe_load((ROOT / 'config' / 'panda_tvsl.yaml').read_text())
    (n_arm,) = _find('docs/user-guide.md', r'\(the (\w+) arm joints, the fingers held\)')
    assert len(panda['smc_controller']['ros__parameters']['joints']) == SPELLED[n_arm]
    # results.md's xArm7: seven revolute joints, seven columns that do not fit a row; four rows
    # without the inertia estimate
    xarm = load_model(scenario(delay.URDF_ARM).controller['model'])
    (seven,) = _find('docs/results.md', r'scenario `xarm7`: (\w+) revolute joints, no gripper')
    (seven_again,) = _find('docs/results.md', r'(\w+) joints do not fit a row')
    assert SPELLED[seven] == SPELLED[seven_again] == xarm.n and not xarm.continuous.any()
    (four,) = _find('docs/results.md', r'band; (\w+) rows run the discrete TVSL without its '
                                       r'inertia estimate')
    urdf_table = _words('docs/results.md').split('<!-- delay-targets-urdf:begin -->')[1] \
        .split('<!-- delay-targets-urdf:end -->')[0]
    assert urdf_table.count('(no inertia estimate') == SPELLED[four]
    # 'keep paper 000's promises one and two periods late': the envelope's delays past 0
    one, two = _find('docs/user-guide.md', r"keep paper 000's promises (\w+) and (\w+) periods "
                                           r'late')
    assert sorted(d for d in delay.TARGET_DELAYS if d) == [SPELLED[one], SPELLED[two]]
