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


# rcl's own match, measured through rclpy (the oracle for applies): section -> node
SECTIONS = ('/**', '/**/smc', '/*/smc', '/ns/*', 'smc', '/smc', '/ns/smc', 'ns/smc', '/ns/**',
            '/*', '/**/*', '/other', '/ns/other', '/**/other')


def test_a_section_applies_as_rcl_matches_it(tmp_path):
    """missing_section_warnings' rule against rcl itself: each section alone in a file, a node
    of that name with and without a namespace; rclpy's overrides say whether it applied."""
    import rclpy
    from rclpy.node import Node

    from tvsl_control.nodes.params_files import applies

    for i, sec in enumerate(SECTIONS):
        f = tmp_path / f's{i}.yaml'
        f.write_text(yaml.safe_dump({sec: {'ros__parameters': {'x': 1}}}))
        for ns in ('', 'ns'):
            ctx = rclpy.Context()
            rclpy.init(context=ctx, args=['t', '--ros-args', '--params-file', str(f)])
            try:
                node = Node('smc', namespace=ns, context=ctx)
                rcl = bool(node._parameter_overrides)
                fqn = node.get_fully_qualified_name()
                node.destroy_node()
            finally:
                rclpy.shutdown(context=ctx)
            assert applies('/' + sec.strip('/'), fqn) == rcl, (sec, fqn, rcl)


def test_a_file_without_a_section_for_the_node_is_said(ros, probe, tmp_path):
    """A section typo (smc_controler:) or a node in a namespace under a plain section: rcl
    ignores the file for the node and the defaults run; the node says so, naming the file's
    sections, and runs on (the default law, read back through the parameter service)."""
    typo = tmp_path / 'typo.yaml'
    typo.write_text(yaml.safe_dump({
        'smc_controler': {'ros__parameters': {'law': 'dlsmc'}},
        'arm_sim': {'ros__parameters': {'lockstep': True}}}))
    params = Params(probe, 'smc_controller')
    probe.start()
    ctl = ros.start(CTL, '--ros-args', '--params-file', str(typo), '-p', 'use_sim_time:=false')
    assert params.client.wait_for_services(timeout_sec=20.0)
    assert params.value('law') == 'tvsl'  # the file did not apply: the default law
    out = ros.stop(ctl)
    assert ctl.returncode == 0, out
    want = (f'--params-file {typo} has no section for this node (/smc_controller), so none of '
            'its parameters apply here and the defaults stand; its sections: /arm_sim, '
            '/smc_controler')  # safe_dump sorts the keys
    assert want in out, out
    assert "'smc_controler' is not 'smc_controller' -- a typo?" in out, out
    # a namespaced node and a plain section of its name: not applied (rcl), said so
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-r', '__ns:=/robot1',
                    '-p', 'autostart:=false')
    assert Params(probe, '/robot1/smc_controller').client.wait_for_services(timeout_sec=20.0)
    out = ros.stop(ctl)
    assert 'has no section for this node (/robot1/smc_controller)' in out, out
    assert '/robot1/smc_controller is in a namespace' in out, out
    # the same file for the node it names: nothing said
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000, '-p', 'autostart:=false')
    assert params.client.wait_for_services(timeout_sec=20.0)
    assert params.value('tvsl.c_f') == [1.0, 2.0]  # paper000's
    out = ros.stop(ctl)
    assert 'has no section' not in out, out
