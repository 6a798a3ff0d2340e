"""tvsl_demo: run a scenario through the real nodes, as a launch file would, then report it.

    tvsl_demo SCENARIO [--output DIR] [--overwrite] [--duration S] [--law LAW] [--compose]

SCENARIO is paper000 | paper001_dlsmc | paper001_dtsmc | panda | xarm7 | scara_trajectories |
xarm7_waypoints or a parameter file. The demo starts mcap_recorder, smc_controller and arm_sim
as separate processes on this machine's loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST),
waits for arm_sim to finish its `duration`, stops the others with SIGINT, and runs itae_report
on the bag (table, JSON, plots under DIR). A scenario with a ``tvsl_demo`` section of
trajectories (scara_trajectories, xarm7_waypoints; cli/demo_planner.py) also sends those, one
after another, on ``smc_controller/joint_trajectory`` as a planner would, and prints when each
was taken in; the report then has a motion per take-in (per waypoint for the tvsl laws).
``--compose`` runs the same three nodes in one process instead (tvsl_control.nodes.compose,
what a component container does): the same bag, delivered intra-process, faster.

DIR may hold other files: the demo writes only ``bag/``, ``nodes.log``, ``report.json`` and
``plots/<itae_report's figures>``. An existing one of those is refused unless ``--overwrite``,
which replaces those (the bag's files through mcap_recorder's own ``overwrite``, the figures
through itae_report's) and nothing else -- ``--output . --overwrite`` leaves a checkout alone.
If a node exits before arm_sim finished, the demo names that node and its exit code.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..core.sim.scenario import ScenarioError, load_scenario


def _node(module: str, *ros_args: str, env: dict, log) -> subprocess.Popen:
    cmd = [sys.executable, '-m', f'tvsl_control.nodes.{module}', '--ros-args', *ros_args]
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen, timeout: float = 15.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
    return proc.wait()


NODE_NAMES = {'recorder': 'mcap_recorder', 'controller': 'smc_controller', 'sim': 'arm_sim'}


def first_exit(procs: dict, but=()):
    """(node name, exit code) of the first started process that has already exited, or None."""
    for key, proc in procs.items():
        if key not in but and proc.poll() is not None:
            return NODE_NAMES.get(key, key), proc.returncode
    return None


def own_outputs(out: Path) -> list[Path]:
    """The demo's files under `out` that exist (what --overwrite may replace)."""
    from .itae_report import PLOT_FILES
    mine = [out / 'bag', out / 'nodes.log', out / 'report.json']
    mine += [out / 'plots' / name for name in PLOT_FILES]
    return [p for p in mine if p.exists() or p.is_symlink()]


def wait_for_subscribers(topics: list[str], timeout: float,
                         name: str = 'tvsl_demo_probe', give_up=None) -> bool:
    """Until every topic has a subscriber (the recorder), so the run loses nothing; False
    on timeout or as soon as `give_up()` is true (a node exited)."""
    import rclpy

    from ..nodes.dds import apply_dds_profile
    apply_dds_profile()  # as the nodes: their profile, quick announcements
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--disable-rosout-logs'])
    try:
        node = rclpy.create_node(name, context=context)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(node.count_subscribers(t) >= 1 for t in topics):
                return True
            if give_up is not None and give_up():
                return False
            time.sleep(0.05)
        return False
    finally:
        context.try_shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tvsl_demo', description=__doc__.split('\n')[0])
    ap.add_argument('scenario', nargs='?', default='paper000')
    ap.add_argument('--output', default='out/demo', help='directory for bag, report and plots')
    ap.add_argument('--overwrite', action='store_true', help='replace an existing output')
    ap.add_argument('--duration', type=float, help='simulated seconds (default: the file\'s)')
    ap.add_argument('--law', help='override smc_controller law')
    ap.add_argument('--timeout', type=float, default=300.0, help='wall-clock limit [s]')
    ap.add_argument('--wait-for-subscribers', type=int, default=2, metavar='N',
                    help='arm_sim holds state 0 until joint_states has N subscribers (default 2: '
                         'controller and recorder; add your own listeners)')
    ap.add_argument('--compose', action='store_true',
                    help='the three nodes in one process (tvsl_control.nodes.compose: '
                         'intra-process delivery, as a component container), not three')
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f'tvsl_demo: {exc}', file=sys.stderr)
        return 2
    from .demo_planner import load_trajectories
    try:
        trajectories = load_trajectories(sc.path)
    except ScenarioError as exc:
        print(f'tvsl_demo: {exc}', file=sys.stderr)
        return 2
    if trajectories and args.compose:
        print('tvsl_demo: --compose does not send the scenario\'s trajectories: run it without '
              '--compose', file=sys.stderr)
        return 2
    out = Path(args.output)
    bag = out / 'bag'
    existing = own_outputs(out)
    if existing and not args.overwrite:
        print(f'tvsl_demo: {", ".join(map(str, existing))} exist(s); pass --overwrite to '
              'replace the demo\'s own outputs', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    for p in existing:
        if p.is_file() and p.parent == out:  # nodes.log, report.json: rewritten below anyway
            p.unlink()
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 80))
    env.setdefault('TVSL_DDS_PROFILE', 'loopback')  # the demo is one host: loopback-only
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'TVSL_DDS_PROFILE')})
    params = ['--params-file', str(sc.path)]
    extra_sim, extra_ctl = [], []
    if args.duration:
        extra_sim += ['-p', f'duration:={args.duration}']
    if args.law:
        extra_ctl += ['-p', f'law:={args.law}']
    if args.compose:
        code = _run_composed(sc, args, bag, env, out)
        if code is not None:
            return code
        return _report_run(sc, bag, out, args.law)
    log = open(out / 'nodes.log', 'w')
    procs = {}
    planner = None
    t_start = time.monotonic()
    try:
        procs['recorder'] = _node('mcap_recorder', '-p', f'output:={bag}',
                                  '-p', f'overwrite:={str(bool(args.overwrite)).lower()}',
                                  env=env, log=log)
        procs['controller'] = _node('smc_controller', *params, *extra_ctl, env=env, log=log)
        if not wait_for_subscribers(['/smc_controller/reference', '/smc_controller/sliding',
                                     '/smc_controller/motion'], 30.0, give_up=lambda: first_exit(procs)):
            gone = first_exit(procs)
            print(f'tvsl_demo: {gone[0]} exited with {gone[1]} at start-up (see '
                  f'{out / "nodes.log"})' if gone else
                  'tvsl_demo: the recorder did not subscribe within 30 s (see nodes.log)',
                  file=sys.stderr)
            return 1
        if trajectories:
            from .demo_planner import Planner
            planner = Planner(trajectories)
            # the controller and the recorder (which subscribes once it sees this publisher)
            if not planner.wait_matched(2, 30.0, give_up=lambda: first_exit(procs)):
                print('tvsl_demo: smc_controller/joint_trajectory did not get the controller '
                      f'and the recorder as subscribers within 30 s (see {out / "nodes.log"})',
                      file=sys.stderr)
                return 1
            planner.send_first()  # taken in at arm_sim's first state
        # lockstep: arm_sim holds state 0 until the controller and the recorder listen
        procs['sim'] = _node('arm_sim', *params, '-p',
                             f'wait_for_subscribers:={args.wait_for_subscribers}', *extra_sim,
                             env=env, log=log)
        deadline = time.monotonic() + args.timeout
        while procs['sim'].poll() is None:
            gone = first_exit(procs, but=('sim',))
            if gone:
                print(f'tvsl_demo: {gone[0]} exited with {gone[1]} before arm_sim finished '
                      f'(see {out / "nodes.log"})', file=sys.stderr)
                return 1
            if time.monotonic() > deadline:
                print(f'tvsl_demo: arm_sim did not finish within {args.timeout:g} s',
                      file=sys.stderr)
                return 1
            time.sleep(0.05)
        rc = procs['sim'].returncode
        wall = time.monotonic() - t_start
        if rc != 0:
            print(f'tvsl_demo: arm_sim exited with {rc} (see {out / "nodes.log"})', file=sys.stderr)
            return 1
        time.sleep(0.3)  # the last command and reference reach the recorder
    finally:
        if planner is not None:
            planner.close()
        for name in ('controller', 'recorder', 'sim'):
            if name in procs:
                _stop(procs[name])
        log.close()
    print(f'{sc.name}: pipeline of 3 processes finished in {wall:.1f} s wall time; bag {bag}')
    if planner is not None:
        print(planner.summary())
    return _report_run(sc, bag, out, args.law)


def _report_run(sc, bag: Path, out: Path, law: str | None = None) -> int:
    from .itae_report import main as report
    rc = report([str(bag), '--params-file', str(sc.path), '--json', str(out / 'report.json'),
                 '--plot', str(out / 'plots'), '--overwrite'])  # out/ is this run's own
    note = finding_note(law or sc.controller.get('law'), sc.controller.get('sample_time'),
                        out / 'report.json') if rc == 0 else None
    if note:
        print(note)
    return rc


_CHECKS = (('velocity_ok', 'max|de| above v_max'), ('acceleration_ok', 'max|dde| above a_max'),
           ('monotone', '|e| rising'))


def finding_note(law, sample_time, report_json: Path) -> str | None:
    """One line when the report's FAIL verdicts are paper 000's finding, not a fault: law (5)
    as printed (``tvsl``) is a continuous-time law, and sampled with the torque held it
    chatters (docs/results.md, "Paper 000's example, reproduced"). None for another law or no FAIL."""
    if law != 'tvsl':
        return None
    try:
        doc = json.loads(report_json.read_text())
    except (OSError, ValueError):
        return None
    fails = {}
    for d in doc.get('motions', [doc]):
        for j in d.get('joints', []):
            for key, text in _CHECKS:
                if j.get(key) is False and text not in fails.setdefault(j['name'], []):
                    fails[j['name']].append(text)
    fails = {k: v for k, v in fails.items() if v}
    if not fails:
        return None
    at = f' at T = {sample_time * 1e3:g} ms' if sample_time else ''
    return ('note: ' + '; '.join(f'{nm}: {", ".join(v)}' for nm, v in fails.items())
            + ' -- the expected finding: law (5) as printed is a continuous-time law, sampled'
            f'{at} with the torque held it chatters (docs/results.md, "Paper 000\'s example, '
            'reproduced"; reproduce paper000 --sweep: the excess vanishes as T falls); '
            '--law tvsl_discrete keeps the promises at this T')


def _run_composed(sc, args, bag: Path, env: dict, out: Path):
    """``--compose``: the three nodes in one process (nodes/compose.py); None once it finished
    its run, else the exit code to return."""
    pairs = [('sim', f'wait_for_subscribers:={args.wait_for_subscribers}'),
             ('recorder', f'output:={bag}'),
             ('recorder', f'overwrite:={str(bool(args.overwrite)).lower()}')]
    if args.duration:
        pairs.append(('sim', f'duration:={args.duration}'))
    if args.law:
        pairs.append(('controller', f'law:={args.law}'))
    cmd = [sys.executable, '-m', 'tvsl_control.nodes.compose']
    for role, pair in pairs:
        cmd += [f'--{role}', pair]
    cmd += ['--ros-args', '--params-file', str(sc.path)]
    t_start = time.monotonic()
    with open(out / 'nodes.log', 'w') as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            rc = proc.wait(args.timeout)
        except subprocess.TimeoutExpired:
            _stop(proc)
            print(f'tvsl_demo: the pipeline did not finish within {args.timeout:g} s',
                  file=sys.stderr)
            return 1
    if rc != 0:
        print(f'tvsl_demo: the composed pipeline exited with {rc} (see {out / "nodes.log"})',
              file=sys.stderr)
        return 1
    print(f'{sc.name}: pipeline of 3 nodes in one process finished in '
          f'{time.monotonic() - t_start:.1f} s wall time; bag {bag}')
    return None


if __name__ == '__main__':
    sys.exit(main())
