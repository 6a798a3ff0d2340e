"""Parameter files as a ROS user writes them: a ``/**`` section shared by every node, beside
per-node sections (real processes, the `ros` fixture)."""
from __future__ import annotations

import yaml

from tvsl_control.nodes.params_files import wildcard_only_names

from test_lifecycle import probe  # noqa: F401 -- the fixture
from test_nodes import PAPER000, Params, finish, wait_until

SIM = 'tvsl_control.nodes.arm_sim'
CTL = 'tvsl_control.nodes.smc_controller'


def shared_file(tmp_path, own=None):
    data = {'/**': {'ros__parameters': {'use_sim_time': False, 'sample_time': 0.002,
                                        'law': 'dlsmc', 'lockstep': False,
                                        'dsmc': {'lambda': [4.0, 4.0]}}}}
    if own:
        data.update(own)
    f = tmp_path / 'shared.yaml'
    f.write_text(yaml.safe_dump(data))
    return str(f)


def test_wildcard_section_with_another_nodes_parameters_starts_both(ros, probe, tmp_path):
    f = shared_file(tmp_path)
    params = Params(probe, 'smc_controller')
    probe.start()
    # arm_sim gets law and dsmc.lambda (smc_controller's), smc_controller gets lockstep
    sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000, '--params-file', f,
                    '-p', 'duration:=0.2', '-p', 'publish_clock:=false')
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '--params-file', f)
    rc, out = finish(ros, sim, timeout=60.0)
    assert rc == 0, out
    assert params.client.wait_for_services(timeout_sec=20.0)
    # the /** values a node owns are taken (law from the shared section)
    assert params.value('law') == 'dlsmc' and params.value('dsmc.lambda') == [4.0, 4.0]
    out = ros.stop(ctl)
    assert ctl.returncode == 0 and 'parameter error' not in out, out


def test_typo_in_the_nodes_own_section_still_exits_2(ros, tmp_path):
    f = shared_file(tmp_path, {'smc_controller': {'ros__parameters': {'lockstep': True}}})
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '--params-file', f)
    rc, out = finish(ros, ctl, timeout=60.0)
    assert rc == 2 and "unknown parameter 'lockstep'" in out, out


def test_wildcard_only_names_reads_sections_and_namespaces(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'a': 1, 'g': {'x': 2}, 'own': 3}},
        '/robot1': {'arm_sim': {'ros__parameters': {'own': 4}}},
        '/robot1/*': {'ros__parameters': {'b': 5}}}))
    argv = ['arm_sim', '--ros-args', '--params-file', str(f), '-p', 'x:=1']
    assert wildcard_only_names('/robot1/arm_sim', argv) == {'a', 'g.x', 'b'}
    assert wildcard_only_names('/arm_sim', argv) == {'a', 'g.x', 'own', 'b'}
    assert wildcard_only_names('/arm_sim', ['arm_sim', '--params-file', str(f)]) == set()


def test_live_gain_of_another_law_is_refused_with_the_reason(ros, probe):
    """README: `ros2 param set /smc_controller dsmc.h "[600.0]"` under paper 000's file (law
    tvsl). The DSMC gains cannot take effect under a TVSL law (law is read-only), so the set is
    refused, naming why; the value stays."""
    params = Params(probe, 'smc_controller')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000)
    assert params.client.wait_for_services(timeout_sec=20.0)
    for name, value in (('dsmc.h', [600.0]), ('dsmc.h', [2.5])):  # invalid or valid alike
        r = params.set(name, value)
        assert not r.successful and "dsmc.h: not used by law 'tvsl'" in r.reason, r.reason
        assert 'dsmc.* parameters apply to dlsmc, dtsmc' in r.reason
        assert params.value('dsmc.h') == [2.0]
    r = params.set('tvsl.gamma', [0.5, 0.5])  # the running law's own gain: accepted
    assert r.successful, r.reason
    ros.stop(ctl)
