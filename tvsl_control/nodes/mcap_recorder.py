"""mcap_recorder: records topics into a rosbag2-compatible MCAP bag (what `ros2 bag record` does).

    mcap_recorder --ros-args -p output:=run1 -p topics:="[joint_states, /clock]"

Parameters (read-only, set at start):
  output        bag directory to create (default ``bag_<YYYY_MM_DD-HH_MM_SS>``)
  topics        topic names; relative names resolve in the node's namespace (default: what the
                demo publishes: joint_states, effort_controller/commands,
                smc_controller/reference, smc_controller/sliding, smc_controller/motion,
                smc_controller/joint_trajectory (the trajectories a planner sent), /clock)
  overwrite     replace an existing bag in `output` (default false: refuse)
  flush_period  the longest time [s] a received message stays in memory before it is in the
                file (a chunk is closed at least this often; default 1.0)

Each topic's type is taken from the ROS graph (polled until a publisher appears, so topics may
come up later). Messages are taken serialized (raw) and written unchanged. Times are those
rosbag2 (Jazzy) writes: log time = the time DDS received the sample (rmw's received_timestamp,
system time), not when this node got round to taking it -- the takes come in batches, and a
bag_play of callback times would replay bursts; with ``use_sim_time`` it is the node's clock
(/clock) at the take, as rosbag2's. Publish time (MCAP's publish_time) = the publisher's source
timestamp. The subscription QoS
adapts to the publishers as rosbag2 does (reliable only if all publishers are, transient local
only if all are), and their offered profiles are stored in the bag. SIGINT or SIGTERM finishes
the bag (summary, metadata.yaml) and the node logs what it recorded. After SIGKILL the bag
still opens, missing at most the last flush_period of messages.
"""
from __future__ import annotations

import collections
import signal
import sys
import threading
import time
from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..bag import definitions
from ..core.params.spec import RECORDER_PARAMS, ParameterError
from ..bag.errors import BagError
from ..bag.metadata import qos_profile_dict, qos_profiles_yaml
from ..bag.writer import BagWriter
from .dds import load_profile
from .usage import exit_on_help
from .executor import make_executor
from .parameters import NodeParameters, startup_failure, teardown_deadline

DEFAULT_TOPICS = next(p.default for p in RECORDER_PARAMS if p.name == 'topics')
OUTPUT_DEFAULT = next(p.default for p in RECORDER_PARAMS if p.name == 'output')  # a time stamp
DISCOVERY_PERIOD = 0.1
QUEUE_DEPTH = 1000
BATCH_WINDOW = 0.001  # s: after taking messages, let more arrive before waiting again
WRITE_PERIOD = 0.005  # s: the writer thread writes what was taken this often


def adapted_qos(infos) -> QoSProfile:
    """A subscription profile compatible with every publisher in `infos` (rosbag2's rule)."""
    profiles = [i.qos_profile for i in infos]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class McapRecorder(Node):

    def __init__(self, **kwargs):
        super().__init__('mcap_recorder', **kwargs)
        # declared from the table as the other nodes (types, ranges, read-only; a typo or a
        # value of the wrong type is a one-line ParameterError, `flush_period:=1` is 1.0 s)
        values = NodeParameters(self, RECORDER_PARAMS).declare()
        output = str(values['output'])
        if output == OUTPUT_DEFAULT:
            output = 'bag_' + time.strftime('%Y_%m_%d-%H_%M_%S')
        topics = values['topics']
        if not output:
            raise BagError('parameter output must name a bag directory')
        if not topics or not all(isinstance(t, str) and t for t in topics):
            raise BagError('parameter topics must be a non-empty list of topic names')
        flush = float(values['flush_period'])

        self.resolved: list[str] = []
        for name in topics:
            full = self.resolve_topic_name(name)
            if full not in self.resolved:
                self.resolved.append(full)
        self.writer = BagWriter(output, overwrite=bool(values['overwrite']),
                                flush_period_s=flush)
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self._subs = {}
        self._failed: set[str] = set()
        self._lock = threading.Lock()
        self._finished = False
        # Taking (the spin loop) and writing (this thread) are decoupled: a slow disk (the
        # writer fsyncs metadata.yaml at every chunk) must not stop the takes, or the readers'
        # histories (QUEUE_DEPTH) overflow and drop messages
        self._queue = collections.deque()
        self.backlog_max = 0
        self._closing = threading.Event()
        self._writer_error = None
        self._now = self.get_clock().handle.get_now  # (.nanoseconds), no Time
        # rosbag2's rule: reception time from rmw, the node's clock only with use_sim_time
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._writer_thread = threading.Thread(target=self._write_loop, name='recorder-writer',
                                               daemon=True)
        self._writer_thread.start()
        self.get_logger().info(
            f'recording into {self.writer.directory}: {", ".join(self.resolved)}')
        self._timer = self.create_timer(DISCOVERY_PERIOD, self._discover)
        self._discover()

    # -------------------------------------------------------------- discovery

    def _discover(self) -> None:
        for topic in self.resolved:
            if topic in self._subs or topic in self._failed:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            types = sorted({i.topic_type for i in infos})
            type_name = types[0]
            if len(types) > 1:
                self.get_logger().warning(
                    f'{topic} is published with several types {types}; recording {type_name}')
            infos = [i for i in infos if i.topic_type == type_name]
            try:
                cls = definitions.message_class(type_name)
                type_hash = str(infos[0].topic_type_hash)
                self.writer.add_topic(
                    topic, type_name, qos_profiles_yaml(qos_profile_dict(i.qos_profile)
                                                        for i in infos),
                    type_description_hash=type_hash if type_hash.startswith('RIHS') else None)
            except BagError as exc:
                self.get_logger().error(f'not recording {topic}: {exc}')
                self._failed.add(topic)
                continue
            qos = adapted_qos(infos)
            self.types[topic] = type_name
            self.counts[topic] = 0
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda msg, info, topic=topic: self._on_message(topic, msg, info),
                qos, raw=True)
            self.get_logger().info(
                f'subscribed to {topic} [{type_name}] '
                f'({qos.reliability.name.lower()}, {qos.durability.name.lower()})')
        if all(t in self._subs or t in self._failed for t in self.resolved):
            self._timer.cancel()

    def _on_message(self, topic: str, data: bytes, info) -> None:
        received = publish = None
        if isinstance(info, dict):
            publish = info.get('source_timestamp')
            if not self._sim_time:
                received = info.get('received_timestamp')
        if not received:  # sim time, or an rmw without reception times: the take's time
            received = self._now().nanoseconds
        if not self._closing.is_set():
            self._queue.append((topic, data, received, publish or received))

    def _write_loop(self) -> None:
        queue, counts = self._queue, self.counts
        while True:
            closing = self._closing.is_set()
            n = len(queue)
            if n > self.backlog_max:
                self.backlog_max = n
            if n:
                with self._lock:
                    try:
                        for _ in range(n):
                            topic, data, now, publish = queue.popleft()
                            self.writer.write(topic, data, now, publish_time_ns=publish)
                            counts[topic] += 1
                    except Exception as exc:  # noqa: BLE001 -- main() reports it, exit 1
                        self._writer_error = exc
                        self._closing.set()
                        queue.clear()
                        return
            elif closing:
                return
            else:
                time.sleep(WRITE_PERIOD)

    # -------------------------------------------------------------- end

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def finish(self) -> None:
        self._closing.set()  # the writer thread writes what was taken, then ends
        self._writer_thread.join()
        with self._lock:
            if self._finished:
                return
            self._finished = True
            self.writer.finish()
        parts = [f'{t} {self.counts[t]} [{self.types[t]}]' for t in self.resolved
                 if t in self.types]
        missing = [t for t in self.resolved if t not in self.types]
        summary = (f'wrote {self.message_count} messages to {self.writer.directory}: '
                   + (', '.join(parts) if parts else 'no topic appeared'))
        if missing:
            summary += '; never published: ' + ', '.join(missing)
        summary += f'; largest write backlog {self.backlog_max} messages'
        self.get_logger().info(summary)


def main(args=None) -> int:
    exit_on_help('mcap_recorder', RECORDER_PARAMS, __doc__, sys.argv if args is None else args)
    dds_line = load_profile('mcap_recorder')  # TVSL_DDS_PROFILE (nodes/dds.py)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node: Optional[McapRecorder] = None
    executor = None
    code = 0
    try:
        node = McapRecorder()
        node.get_logger().info(dds_line)
        # lean: raw takes drained in batches (TVSL_EXECUTOR=default: rclpy's executor)
        executor = make_executor(node, batch_window=BATCH_WINDOW)
        while not stop.is_set() and rclpy.ok() and node._writer_error is None:
            executor.spin_once(timeout_sec=0.1)
        # take what is already queued, briefly, before closing the bag
        last, quiet_since, deadline = -1, time.monotonic(), time.monotonic() + 0.5
        while rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if node.message_count != last:
                last, quiet_since = node.message_count, time.monotonic()
            elif time.monotonic() - quiet_since > 0.1:
                break
    except ParameterError as exc:
        code = startup_failure(None, 'mcap_recorder', exc)
    except BagError as exc:
        print(f'mcap_recorder: error: {exc}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.finish()
            if node._writer_error is not None:
                print(f'mcap_recorder: error: {node._writer_error}', file=sys.stderr)
                code = 1
        with teardown_deadline():  # the bag is finished: the DDS teardown may not hang
            if node is not None:
                if executor is not None:
                    executor.remove_node(node)
                node.destroy_node()
            if executor is not None:
                executor.shutdown()
            rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


if __name__ == '__main__':
    sys.exit(main())
