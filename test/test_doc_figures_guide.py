"""docs/user-guide.md's prose figures, read from the page and held against what they describe
(issue 27: a printed number is generated and recomputed, asserted against the product, or
removed).

Each figure is captured from the page's text (whitespace flattened) by a regex and compared
with the product's constant, a quick in-process call, a computation from the product's data,
or -- where the page states what a test asserts -- the literal in that test's own source.
Nothing here spawns a node, initialises rclpy or touches DDS.
"""
from __future__ import annotations

import ast
import inspect
import re
import types
from pathlib import Path

import numpy as np
import pytest
import yaml

from test_doc_figures_pages import SPELLED

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / 'docs' / 'user-guide.md'
ERD = 'example-robot-data/'
WORDS = SPELLED  # the counts the pages spell out (test_doc_figures_pages)


def _page() -> str:
    return ' '.join(GUIDE.read_text().split())


def printed(pattern: str) -> tuple:
    """The groups of the one place `pattern` matches in the guide."""
    found = list(re.finditer(pattern, _page()))
    assert len(found) == 1, (pattern, [m.group(0) for m in found])
    return found[0].groups()


def number(text: str) -> float:
    return float(WORDS.get(text, text))


def _source(obj) -> str:
    return inspect.getsource(obj)


def _literal_after(source: str, pattern: str):
    """The Python literal captured by `pattern` (one match) in `source`."""
    found = re.findall(pattern, source)
    assert len(found) == 1, (pattern, found)
    return ast.literal_eval(found[0])


def _yaml(name: str) -> dict:
    return yaml.safe_load((ROOT / 'config' / name).read_text())


def _bench_md() -> str:
    return (ROOT / 'BENCHMARKS.md').read_text()


# ------------------------------------------------------------------ settings and thresholds
def _trajectory_depth():
    from tvsl_control.nodes import trajectory_input
    return trajectory_input.TRAJECTORY_DEPTH


def _default(table: str, name: str):
    from tvsl_control.core.params import spec, tables
    params = {'plant': tables.PLANT_PARAMS, 'controller': tables.CONTROLLER_PARAMS,
              'scheduling': spec.SCHEDULING_PARAMS}[table]
    return {p.name: p.default for p in params}[name]


def _controller_warn_every():
    from tvsl_control.nodes import controller_status, trajectory_input
    assert trajectory_input.WARN_EVERY is controller_status.WARN_EVERY
    return controller_status.WARN_EVERY


def _module_attr(module: str, name: str):
    import importlib
    return lambda: getattr(importlib.import_module(module), name)


def _wait_timeout_default():
    from tvsl_control.nodes.bag_play import parse_args
    return parse_args(['bag', '--wait-for', 'effort_controller/commands']).wait_timeout


def _hardware(name: str):
    return lambda: _yaml('hardware.yaml')['smc_controller']['ros__parameters'][name]


def _delay_stats_bins():
    from tvsl_control.core.sim.command_timing import DelayStats
    return DelayStats.BINS_PER_PERIOD


def _window_thousands():
    from tvsl_control.bag.reader import WINDOW_MESSAGES
    return round(WINDOW_MESSAGES / 1000)


def _lag_seconds():
    from tvsl_control.join import LAG_NS
    return LAG_NS * 1e-9


def _envelope_columns():
    from tvsl_control import envelope
    from tvsl_control.cli import itae_report
    default = inspect.signature(envelope.Envelopes).parameters['columns'].default
    assert 'columns=' not in _source(itae_report)  # --plot keeps the default
    return default


def _stop_flush():
    from tvsl_control.nodes import lifecycle
    assert inspect.signature(lifecycle.publish_acknowledged).parameters['timeout'].default \
        == lifecycle.STOP_FLUSH
    return lifecycle.STOP_FLUSH


#: (the guide's sentence with its figure as a group, the product's value)
CONSTANTS = [
    (r'subscribed by smc_controller \(reliable, volatile, depth (\d+)\)', _trajectory_depth),
    (r'\(q_d moves by more than dq_d explains, (\S+) rad: a new target\)',
     _module_attr('tvsl_control.join', 'JUMP_TOL')),
    (r'Memory: one reader window \(~(\d+) k messages\)', _window_thousands),
    (r'the rows not yet final \(about (\d+) s of log time\)', _lag_seconds),
    (r'`--plot` keeps a min/max envelope of (\d+) columns per series', _envelope_columns),
    (r'with a warning naming the rule \(once per (\d+) s per rule\)', _controller_warn_every),
    (r'A state unanswered for (\S+) s is sent again',
     _module_attr('tvsl_control.nodes.bag_play', 'RESEND_PERIOD')),
    (r'after `--wait-timeout` \((\S+) s\) it is counted unanswered', _wait_timeout_default),
    (r'`command_delay` = d \(periods, default (\d+)\) holds the command',
     lambda: _default('plant', 'command_delay')),
    (r'publishes a `diagnostic_msgs/DiagnosticArray` on `/diagnostics` every (\S+) s: status',
     _module_attr('tvsl_control.nodes.arm_sim', 'DIAGNOSTICS_PERIOD')),
    (r'`commands in flight` \(resolution T / (\d+)\)', _delay_stats_bins),
    (r'rebuilt when a locked joint moved by more than (\S+) rad \(or m\) since the last build',
     _module_attr('tvsl_control.core.dynamics.joint_view', 'LOCK_TOLERANCE')),
    (r"from the arm's own model, w = (\d+) rad/s \(`C dq \+ G",
     _module_attr('tvsl_control.core.sim.plant', 'GRIPPER_HOLD_OMEGA')),
    (r'Only a non-finite state, or one beyond (\S+) rad \(m\) or rad/s, stops the run',
     _module_attr('tvsl_control.core.sim.end_stop', 'ABSURD')),
    (r'with the RK4 arithmetic in numpy from (\d+) joints on',
     _module_attr('tvsl_control.core.sim.integrate', 'VECTOR_FROM')),
    (r'asks what ros2_control_node asks, SCHED_FIFO (\d+) and the memory locked',
     _hardware('thread_priority')),
    (r'The defaults are (\d+) / \w+: the package\'s scenarios',
     lambda: _default('scheduling', 'thread_priority')),
    (r'\(a plant of another period is one line, not a warning every (\d+) s;',
     _controller_warn_every),
    (r'the law compensates by predicting the state at which its command takes effect; (\d+) '
     r'for this set-up', _hardware('command_delay')),
    (r'\*\*Which law\*\*: `tvsl_discrete` with `command_delay: (\d+)` and its defaults',
     _hardware('command_delay')),
    (r'a period at a time, up to (\d+); core/control/tvsl_discrete.py\)',
     _module_attr('tvsl_control.core.control.tvsl_discrete', 'MAX_LATE_START')),
    (r'publishes the stop command and waits \(at most (\S+) s\) for its subscribers\' '
     r'acknowledgement', _stop_flush),
]


@pytest.mark.parametrize('pattern,value', CONSTANTS, ids=[p[:40] for p, _ in CONSTANTS])
def test_a_printed_setting_is_the_products(pattern, value):
    (doc,) = printed(pattern)
    assert float(doc) == float(value()), (pattern, doc, value())


def test_the_trajectory_subscription_is_reliable_and_volatile():
    """'(reliable, volatile, depth 10)': QoSProfile's defaults, which the subscription keeps."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from tvsl_control.nodes import trajectory_input
    printed(r'subscribed by smc_controller \((reliable), (volatile), depth \d+\)')
    src = _source(trajectory_input.TrajectoryNode._init_trajectory_input)
    assert 'QoSProfile(depth=TRAJECTORY_DEPTH)' in src
    qos = QoSProfile(depth=trajectory_input.TRAJECTORY_DEPTH)
    assert (qos.reliability, qos.durability) == (ReliabilityPolicy.RELIABLE,
                                                 DurabilityPolicy.VOLATILE)


def test_the_scheduling_defaults_are_0_and_false():
    prio, lock = printed(r'The defaults are (\d+) / (\w+): the package\'s scenarios')
    assert (int(prio), lock) == (_default('scheduling', 'thread_priority'),
                                 str(_default('scheduling', 'lock_memory')).lower())
    assert _hardware('lock_memory')() is True  # '... SCHED_FIFO 50 and the memory locked'


# ------------------------------------------------------------------ itae_report and the bench
def test_the_report_memory_bag_is_the_benchmarks():
    """'(BENCHMARKS.md: a 1-hour 1 kHz bag)': the bag `make bench` writes for itae_report."""
    from benchmarks import bag_figures, bagfile
    hours, khz = printed(r'\(BENCHMARKS\.md: a (\d+)-hour (\d+) kHz bag\)')
    params = inspect.signature(bagfile.write_pipeline_bag).parameters
    assert params['duration'].default == int(hours) * 3600.0
    assert params['rate'].default == int(khz) * 1000.0
    src = _source(bag_figures.itae_report_figure)
    assert f'else {int(hours) * 3600.0}' in src
    assert 'write_pipeline_bag(bagdir, duration=duration)' in src  # the default rate


def test_the_loaded_host_figures_are_the_benchmarks_runs():
    """"paper 000's arm at 1 kHz on 2 vCPUs": the rate of BENCHMARKS.md's rows the paragraph
    quotes (test_readme holds their cells) and the machine they were measured on."""
    from benchmarks import dds_realtime
    khz, cpus = printed(r"paper 000's arm at (\d+) kHz on (\d+) vCPUs, two `while True: pass` "
                        r'beside')
    bench = _bench_md()
    rows = re.findall(r'^\| DDS real time \| (\d+) kHz, (?:2 processes|composed), '
                      r'thread_priority 50 \+ lock_memory, two busy loops beside: ', bench, re.M)
    assert len(rows) == 4 and set(rows) == {khz}, rows
    assert {r for _, r, _, busy, _ in dds_realtime.REALTIME_KINDS if busy} == \
        {int(khz) * 1000.0}
    m = re.search(r'^\| cores \| (\d+) logical, (\d+) usable \|', bench, re.M)
    assert m and m.group(2) == cpus, m
    assert dds_realtime.BUSY_CODE == 'while True: pass'


def test_the_urdf_plant_bench_runs_1_and_4_sub_steps():
    from benchmarks import plant_figures
    a, b = printed(r'beside the real-time factors of both layouts at (\d+) and (\d+) sub-steps')
    kinds = _literal_after(_source(plant_figures.urdf_plant),
                           r'configs = (\(\(.*?\)\))\n')
    assert {sub for sub, _ in kinds} == {int(a), int(b)}
    assert {composed for _, composed in kinds} == {False, True}  # both layouts


# ------------------------------------------------------------------ trajectories
def test_the_scara_trajectories_and_their_take_ins():
    """'three trajectories ... 1.2 s each', 'taken in at 0, 1.2 and 2.4 s': the scenario's
    tvsl_demo section, each stamped where the one before ends."""
    import test_trajectory_demo
    section = _yaml('paper001_dtsmc_trajectories.yaml')['tvsl_demo']['ros__parameters']
    names = section['trajectories']
    (each,) = printed(r'quintic with the joints in another order, linear; (\S+) s each\)')
    assert len(names) == 3 and {section[n]['time_from_start'][-1] for n in names} == \
        {float(each)}
    *starts, rms = printed(r"In lockstep the SCARA's three are taken in at (\S+), (\S+) and "
                           r'(\S+) s, rms \|e\| under (\S+) \[rad \| m\] per joint')
    ends = np.cumsum([0.0] + [section[n]['time_from_start'][-1] for n in names[:-1]])
    assert [float(s) for s in starts] == pytest.approx(ends.tolist(), abs=1e-12)
    bound = _literal_after(_source(test_trajectory_demo), r"< j\['rms_error'\] < (\S+)")
    assert float(rms) == bound


# ------------------------------------------------------------------ bag_play and test_replay
def test_the_replay_summary_line_is_bag_plays():
    """The example last line: bag_play's own summary for a replay of test_replay's states."""
    import test_replay
    from tvsl_control.nodes.bag_play import Player
    played, answered, states, late, resent, tail = printed(
        r'e\.g\. `played (\d+) messages in \.\.\. s; (\d+) of (\d+) messages of /joint_states '
        r'answered on /effort_controller/commands \((\d+) not within (?:\S+) s, (\d+) '
        r're-sent\)`(\. Answers)')
    assert int(played) == int(answered) == int(states) == test_replay.N_STATES
    player = types.SimpleNamespace(answered=int(answered), states=int(states),
                                   paced='/joint_states',
                                   answer_topic='/effort_controller/commands',
                                   unanswered=int(late), resent=int(resent),
                                   args=types.SimpleNamespace(wait_timeout=_wait_timeout_default()))
    line = f'played {played} messages in ... s' + Player.answer_summary(player)
    assert f'e.g. `{line}`{tail}' in _page(), line


def test_test_replay_is_described_as_it_runs():
    """'records 2 s ... at least 99 % of its 1001 states ... within 1e-9 N m': test_replay's
    settings and bounds; 1001 states = 2 s at paper 000's T, both ends included."""
    import test_replay
    secs, share, states, torque = printed(
        r'`test_replay` records (\S+) s of paper 000 in lockstep and replays it this way into a '
        r'fresh controller: at least (\d+) % of its (\d+) states answered \(re-sends aside\), '
        r'every torque within (\S+) N m of the recorded one')
    assert float(secs) == test_replay.DURATION
    assert int(states) == test_replay.N_STATES
    T = {c['ros__parameters']['sample_time'] for c in _yaml('paper000_tvsl.yaml').values()}
    assert len(T) == 1
    assert int(states) == round(float(secs) / T.pop()) + 1
    src = _source(test_replay.test_a_recorded_lockstep_run_replays_state_for_state)
    assert _literal_after(src, r'assert share >= (\S+)\n') == int(share) / 100
    assert _literal_after(src, r'assert worst <= (\S+)\n') == float(torque)


# ------------------------------------------------------------------ arm_sim's command delay
def test_the_lockstep_delays_test_command_delay_runs():
    import test_command_delay
    ds = printed(r'`test/test_command_delay.py` holds lockstep runs at d = (\d+), (\d+), (\d+) '
                 r'to a reference')
    src = _source(test_command_delay)
    runs = _literal_after(src, r"@pytest\.mark\.parametrize\('delay', (\[[^\]]*\])\)\n"
                               r'def test_lockstep_delay_holds_the_answer_to_state_k_minus_d')
    assert [int(d) for d in ds] == runs


# ------------------------------------------------------------------ exit codes (in-process)
def test_a_profile_path_that_does_not_exist_exits_2(monkeypatch, tmp_path, capsys):
    from tvsl_control.nodes.dds import load_profile
    (code,) = printed(r'\| a path \| that XML profile file \(must exist; anything else: one '
                      r'line, exit (\d+)\)')
    monkeypatch.setenv('TVSL_DDS_PROFILE', str(tmp_path / 'none.xml'))
    with pytest.raises(SystemExit) as exc:
        load_profile('arm_sim')
    assert exc.value.code == int(code)
    assert capsys.readouterr().err.count('\n') == 1  # one line


def test_thread_priority_with_lockstep_exits_2_before_rclpy(monkeypatch, capsys):
    import rclpy

    from tvsl_control.nodes.arm_sim import ArmSim
    from tvsl_control.nodes.parameters import run_node
    (code,) = printed(r'`thread_priority` > 0 with `lockstep: true` is refused at start-up '
                      r'\(exit (\d+)\)')
    def no_init(*a, **k):
        raise AssertionError('rclpy.init called: the refusal must come before it')
    monkeypatch.setattr(rclpy, 'init', no_init)
    rc = run_node('arm_sim', ArmSim, ['arm_sim', '--ros-args', '-p', 'lockstep:=true',
                                      '-p', 'thread_priority:=50'])
    assert rc == int(code)
    assert 'with lockstep: true is refused' in capsys.readouterr().err


def test_shutdown_exit_0_is_what_test_lifecycle_invalid_asserts():
    """'(exit 0)' of `shutdown`: a process test (test_lifecycle_invalid) shuts the controller
    down and asserts its exit status; the guide's two mentions are that status."""
    import test_lifecycle_invalid
    (a,) = printed(r'`shutdown` publishes the stop command and ends the process \(exit (\d+)\)')
    (b,) = printed(r'\(`shutdown`: the process ends, exit (\d+)\)')
    src = _source(test_lifecycle_invalid
                  .test_invalid_transitions_are_refused_in_every_state_and_shutdown_ends)
    status = _literal_after(src, r'TRANSITION_ACTIVE_SHUTDOWN\)\)\n.*\n.*\n.*\n\s*assert '
                                 r'ctl\.returncode == (\d+)')
    assert int(a) == int(b) == status


# ------------------------------------------------------------------ URDF arms
def test_kinova_all_joints_and_5_of_6():
    import test_urdf_arms as arms
    from tvsl_control.core.dynamics.load import load_model
    sub, n = printed(r'Kinova \(all joints, and (\d+) of (\d+)\)')
    assert load_model(ERD + arms.URDFS['kinova']).n == int(n)
    assert arms.ARMS['kinova'][0] == [] and len(arms.ARMS['kinova5'][0]) == int(sub)
    assert arms.URDFS['kinova5'] == arms.URDFS['kinova']


def test_tiago_48_joints_two_continuous_wheels_and_its_plant_step():
    """'TIAGo ... (48 joints, two continuous wheels)', and 'one arm_sim step at 4 sub-steps is
    16 ABA calls plus one RNEA for the held joints': the calls counted on arm_sim's plant."""
    import pinocchio as pin

    import test_urdf_arms as arms
    from tvsl_control.core.dynamics.load import load_model
    from tvsl_control.core.sim.plant import Plant
    n, wheels = printed(r"TIAGo's raw URDF with its arm as `joints` \((\d+) joints, (\w+) "
                        r'continuous wheels\)')
    n2, sub, abas, rneas = printed(r'\*\*Big models\*\* \(TIAGo, (\d+) joints\): one arm_sim '
                                   r'step at (\d+) sub-steps is (\d+) ABA calls plus (\w+) RNEA '
                                   r'for the held joints')
    assert int(sub) == _default('plant', 'substeps')
    counts = {}

    def counted(name):
        real = getattr(pin, name)

        def call(*a, **k):
            counts[name] = counts.get(name, 0) + 1
            return real(*a, **k)
        return call
    # a fresh model: its integrator (built at the first step) takes the counting functions
    mp = pytest.MonkeyPatch()
    try:
        for name in ('aba', 'rnea'):
            mp.setattr(pin, name, counted(name))
        model = load_model(ERD + arms.URDFS['tiago'])
        assert model.n == int(n) == int(n2)
        cont = np.flatnonzero(model.continuous)
        assert len(cont) == number(wheels)
        assert all('wheel' in model.joint_names[i] for i in cont)
        arm = arms.ARMS['tiago'][0]
        idx = [model.joint_names.index(j) for j in arm]
        q0 = np.clip(np.array(arms.ARMS['tiago'][1]), model.position_lower, model.position_upper)
        plant = Plant(model, 0.002, q0, commanded=idx, substeps=int(sub))
        for _ in range(2):
            counts.clear()
            plant.command(np.zeros(len(idx)))
            plant.advance()
            assert counts == {'aba': int(abas), 'rnea': number(rneas)}, counts
    finally:
        mp.undo()


def test_the_held_joints_figures():
    """'at 1 rad/s^2', 'within 0.4 mm ... 1.4 mrad ... the test holds < 0.45 mm and < 1.45
    mrad': test_urdf_arms' a_max and its bound, half a unit of the printed digit above the
    printed figure; 'to 1e-9 rad': its in-process against lockstep bound."""
    import test_urdf_arms as arms
    mm, mrad, a_max, mm_b, mrad_b = printed(
        r"Panda's fingers stay within (\S+) mm and Z1's gripper within (\S+) mrad while the arm "
        r'moves at (\S+) rad/s\^2 \(to the digit printed: the test holds < (\S+) mm and < (\S+) '
        r'mrad\)')
    # the bounds test_urdf_arms enforces (its own reading of the printed figures)
    enforced = (arms.printed("Panda's fingers stay within NUM mm", rounded=True),
                arms.printed("Z1's gripper within NUM mrad", rounded=True))
    assert enforced == pytest.approx((float(mm_b), float(mrad_b)), rel=1e-12), enforced
    assert (float(mm), float(mrad)) < (float(mm_b), float(mrad_b))
    src = _source(arms.test_arm_through_the_nodes_keeps_eq12_within_its_limits)
    assert _literal_after(src, r"'tvsl': \{'v_max': \[\], 'a_max': (\[[^\]]*\])") == \
        [float(a_max)]
    (tol,) = printed(r"gives the lockstep nodes' `joint_states`, fingers included, to (\S+) rad "
                     r'\(`test_urdf_arms\.py`\)')
    src = _source(arms.test_panda_with_its_fingers_held_in_process_equals_the_nodes_in_lockstep)
    assert _literal_after(src, r'assert err\.max\(\) < (\S+)\n') == float(tol)


def test_panda_velocity_limits_and_the_refusal_message():
    from tvsl_control.core.dynamics.load import load_model
    from tvsl_control.core.params.tables import ParameterError, build_law
    from tvsl_control.core.sim.scenario import load_scenario
    v1, v7 = printed(r'within 1e-5 of it \(relative\): (\S+) and (\S+) rad/s; `test_urdf_arms')
    printed(r'joints 1 and 7 given targets')
    model = load_model(ERD + 'panda_description/urdf/panda.urdf')
    limits = dict(zip(model.joint_names, model.velocity_limits))
    assert (v1, v7) == (f"{limits['panda_joint1']:g}", f"{limits['panda_joint7']:g}")
    (message,) = printed(r'is refused naming the joint and the limit it breaks \(`(.*?)`\)')
    m = re.match(r'target_positions\[(\d+)\] = (\S+) for ', message)
    sc = load_scenario('panda')
    target = list(sc.controller['target_positions'])
    target[int(m.group(1))] = float(m.group(2))
    with pytest.raises(ParameterError) as exc:
        build_law({**sc.controller, 'target_positions': target})
    assert str(exc.value) == message


# ------------------------------------------------------------------ your own robot
def test_which_law_inertia_band_is_the_delay_studys_wide_target():
    from tvsl_control.studies import delay
    lo, hi = printed(r'with the inertia off by (\S+)-(\S+)x \("Command delay and model error"\)')
    assert (float(lo), float(hi)) == delay.WIDE['kappa']


def test_the_applied_effort_drift_run_is_test_tvsls():
    """'in-process (paper 000, declared delay 0, 6 s), with 20 % of the commands held a period
    late at random': test_tvsl's run (its horizon, its share of late commands, paper 000's
    command_delay, which it does not override)."""
    import test_tvsl
    from tvsl_control.core.params.tables import build_law
    from tvsl_control.core.sim.scenario import load_scenario
    delay, secs, share = printed(r'in-process \(paper 000, declared delay (\d+), (\S+) s\), with '
                                 r'(\d+) % of the commands held a period late at random')
    assert float(secs) == test_tvsl.HORIZON
    src = _source(test_tvsl.test_discrete_tvsl_uses_the_torque_that_was_really_applied)
    assert _literal_after(src, r'\.random\(N\) < (\S+)\n') == int(share) / 100
    assert 'command_delay' not in src and "load_scenario('paper000')" in src
    sc = load_scenario('paper000').with_overrides(controller={'law': 'tvsl_discrete'})
    assert build_law(sc.controller).delay == int(delay)  # as the test builds it


def test_the_live_target_run_is_test_live_targets():
    import test_live_target
    khz, prio = printed(r'`test_live_target\.py` runs this on the xArm7 at (\d+) kHz in real '
                        r'time, both nodes at `thread_priority: (\d+)`')
    assert test_live_target.PERIOD == 1.0 / (int(khz) * 1000)
    assert f'thread_priority:={prio}' in test_live_target.RT
    count, = printed(r"for a new target and for a trajectory of (\w+) points")
    assert WORDS[count] == len(test_live_target.POINT_TIMES)
    plus, = printed(r"up to the controller's last answer, plus (\d+) \(a stall is a run")
    assert int(plus) == test_live_target.LOCK_ALLOWANCE


def test_the_take_tolerance_is_prepared_rtol():
    """'with the take's tolerance at 1e-3 (`PREPARED_RTOL`, ...)': the constant the start
    compares a prepared design's e(0) with."""
    from tvsl_control.core.control.tvsl import PREPARED_RTOL
    rtol, = printed(r"with the take's tolerance at (\S+) \(`PREPARED_RTOL`")
    assert float(rtol) == PREPARED_RTOL
