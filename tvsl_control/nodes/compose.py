"""The pipeline in one process: mcap_recorder, smc_controller and arm_sim as three nodes of one
context, spun by one lean loop (what a ROS 2 user does with a component container).

    python -m tvsl_control.nodes.compose [--sim NAME:=VALUE]... [--controller NAME:=VALUE]...
        [--recorder NAME:=VALUE]... [--no-recorder] --ros-args --params-file FILE

``tvsl_demo --compose`` runs this. The ``--ros-args`` (a params file with one section per node,
``-r`` remaps) are every node's, as a launch file's; ``--sim``, ``--controller``, ``--recorder``
add a ``-p NAME:=VALUE`` for that node alone (a global ``-p duration:=6`` would reach the
controller too, which refuses a parameter it does not have). The nodes stay separate Node
objects with their own parameters and services: ``ros2 param set /smc_controller ...`` works as
with three processes. The process ends when arm_sim has finished its ``duration`` (exit code
arm_sim's; 1 if the recorder failed), or on SIGINT / SIGTERM.

Why: in lockstep each step crosses two processes twice (state to the controller, command back)
and reaches the recorder five times; across processes every delivery is a shared-memory push and
the wake-up of a listener thread and then of the receiver's spin loop, tens of microseconds each
on this machine (BENCHMARKS.md, "Lockstep through DDS"). One context is one DDS participant
(rmw_fastrtps, Jazzy), and Fast DDS hands a sample to a reader of the same process in the
writer's thread (``IntraprocessDelivery``, FULL by default in Fast DDS 2.x:
``LibrarySettingsAttributes::intraprocess_delivery = INTRAPROCESS_FULL``; rclpy 7.1.6 ships
Fast DDS 2.14.5): a publish puts the message in the reader's history, and the next pass of
the one loop takes it -- no thread is woken.

The order of the end is the three-process demo's: arm_sim finishes, what it and the controller
published is taken, the controller is destroyed (its stop command goes out and is recorded),
then the recorder closes the bag. The bag holds the same messages as the three-process bag.
"""
from __future__ import annotations

import argparse
import sys
import time

ROLES = ('recorder', 'controller', 'sim')
NAMES = {'recorder': 'mcap_recorder', 'controller': 'smc_controller', 'sim': 'arm_sim'}
SUBSCRIBE_TIMEOUT = 30.0  # s: the recorder subscribes to every topic once it has a publisher
DRAIN_QUIET = 0.05  # s without a message taken: what was published has been taken


class ComposeError(ValueError):
    """A per-node argument that is not NAME:=VALUE."""


def node_args(pairs) -> list:
    """``['--ros-args', '-p', 'a:=1', ...]`` for a node's own NAME:=VALUE pairs."""
    out = []
    for pair in pairs or ():
        name, sep, _ = pair.partition(':=')
        if not sep or not name:
            raise ComposeError(f'{pair!r}: expected NAME:=VALUE (a node parameter)')
        out += ['-p', pair]
    return ['--ros-args', *out] if out else []


def parse(argv) -> tuple:
    """(per-role argument lists, the ROS arguments) from the command line; no 'recorder'
    entry with ``--no-recorder``."""
    argv = list(argv)
    ros = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    ap = argparse.ArgumentParser(prog='compose', description=__doc__.split('\n')[0])
    for role in ROLES:
        ap.add_argument(f'--{role}', action='append', default=[], metavar='NAME:=VALUE',
                        help=f'a parameter of {NAMES[role]} alone')
    ap.add_argument('--no-recorder', action='store_true',
                    help='arm_sim and smc_controller only (the real-time benchmark)')
    ns = ap.parse_args(argv[:ros])
    out = {role: getattr(ns, role) for role in ROLES}
    # the recorder subscribes to joint_states once arm_sim exists: state 0 waits for it and the
    # controller (a later --sim wait_for_subscribers:=N wins)
    if not ns.no_recorder:
        out['sim'] = ['wait_for_subscribers:=2', *out['sim']]
    else:
        del out['recorder']
    return {role: node_args(pairs) for role, pairs in out.items()}, argv[ros:]


def _drain(executor, recorder, quiet: float = DRAIN_QUIET, limit: float = 2.0) -> None:
    """Spin until nothing was taken for `quiet` s (at most `limit` s)."""
    last, since = -1, time.monotonic()
    end = since + limit
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.005)
        # the lean loop counts its takes; rclpy's executor (TVSL_EXECUTOR=default) does not
        count = getattr(executor, 'taken', None)
        if count is None:
            if recorder is None:
                return
            count = len(recorder._queue) + recorder.message_count
        if count != last:
            last, since = count, time.monotonic()
        elif time.monotonic() - since > quiet:
            return


def _wait_subscribed(executor, recorder, stop, timeout: float = SUBSCRIBE_TIMEOUT) -> bool:
    """Spin until the recorder has subscribed to (or given up on) every one of its topics that
    has a publisher in this process: the run then loses nothing to discovery."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop:
        recorder._discover()
        pending = [t for t in recorder.resolved if t not in recorder._subs
                   and t not in recorder._failed and recorder.count_publishers(t) > 0]
        if not pending:
            return True
        executor.spin_once(timeout_sec=0.02)
    return False


def run(argv=None) -> int:
    """The composed pipeline's main (see the module docstring); the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from ..bag.errors import BagError
    from . import scheduling
    from .arm_sim import ArmSim
    from .dds import load_profile
    from .executor import make_executor
    from .mcap_recorder import McapRecorder
    from .parameters import ShutdownSignals, startup_failure, teardown_deadline
    from .smc_controller import SmcController

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        per_node, ros_args = parse(argv)
    except ComposeError as exc:
        print(f'compose: error: {exc}', file=sys.stderr)
        return 2
    try:  # one process: the pipeline's request, before rclpy.init (nodes/scheduling.py)
        sched = scheduling.apply(scheduling.merged(
            scheduling.request('arm_sim', [*ros_args, *per_node['sim']], lockstep_rule=True),
            scheduling.request('smc_controller', [*ros_args, *per_node['controller']])))
    except ValueError as exc:
        return startup_failure(None, 'compose', exc)
    dds_line = load_profile('compose')
    rclpy.init(args=['compose', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    stop = ShutdownSignals()
    factories = {'recorder': McapRecorder, 'controller': SmcController}
    nodes = {}
    executor = None
    code = 0
    try:
        role = 'recorder'
        try:
            # as tvsl_demo: recorder and controller; arm_sim once the recorder has subscribed
            # to the controller's topics (it then holds state 0 for its wait_for_subscribers)
            for role in ('recorder', 'controller'):
                if role in per_node:
                    nodes[role] = factories[role](cli_args=per_node[role] or None)
            executor = make_executor(list(nodes.values()))
            nodes['controller'].begin()
            if 'recorder' in nodes and not _wait_subscribed(executor, nodes['recorder'], stop) \
                    and not stop:
                nodes['recorder'].get_logger().warn(
                    'not every topic was subscribed in time; recording on')
            role = 'sim'
            nodes['sim'] = ArmSim(cli_args=per_node['sim'] or None)
        except BagError as exc:
            print(f'compose: mcap_recorder: error: {exc}', file=sys.stderr)
            return 1
        except ValueError as exc:  # ParameterError, DesignError, ModelError, ...
            return startup_failure(None, NAMES[role], exc)
        sim, rec = nodes['sim'], nodes.get('recorder')
        sim.get_logger().info(dds_line + f'; composed: {len(nodes)} nodes, one process')
        sched.log(sim.get_logger())
        # one loop over the three, in this order: a state published by arm_sim is taken by
        # the recorder and the controller, whose command arm_sim takes in the same pass
        executor.add_node(sim)
        try:
            sim.begin()
            while rclpy.ok() and not sim.done and not stop and \
                    (rec is None or rec._writer_error is None):
                executor.spin_once(timeout_sec=0.05)
            _drain(executor, rec)  # the last command, reference, sliding
            code = _end(executor, nodes, 'sim')
            _end(executor, nodes, 'controller')  # its stop command goes out ...
            _drain(executor, rec)  # ... and is recorded
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    finally:
        if executor is not None:  # a signal or an error before the normal end
            if 'sim' in nodes:
                code = _end(executor, nodes, 'sim')
            if 'controller' in nodes:
                _end(executor, nodes, 'controller')
        rec = nodes.pop('recorder', None)
        if rec is not None:
            rec.finish()
            if rec._writer_error is not None:
                print(f'compose: mcap_recorder: error: {rec._writer_error}', file=sys.stderr)
                code = 1
        with teardown_deadline():
            if rec is not None:
                rec.destroy_node()
            for node in nodes.values():  # a start-up failure: the nodes built so far
                node.destroy_node()
            if executor is not None:
                executor.shutdown()
            rclpy.try_shutdown()
    return code


def _end(executor, nodes: dict, role: str) -> int:
    """finish() and destroy one node (the controller's destroy publishes its stop command)."""
    node = nodes.pop(role)
    from .parameters import teardown_deadline
    code = node.finish()
    executor.remove_node(node)
    with teardown_deadline():
        node.destroy_node()
    return code or 0


def main(argv=None) -> int:
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
