"""bag_play: replays a recorded bag, the job of `ros2 bag play`.

    bag_play BAG [--rate R] [--loop] [--topics T [T ...]] [--clock [HZ]]
                 [--delay S] [--wait-for-subscribers [TIMEOUT]] [--by-stamp]
                 [--wait-for ANSWER [--wait-after STATES] [--wait-timeout S]] [--ros-args ...]

Messages are published serialized, exactly as recorded, on the recorded topic names (remaps
given with --ros-args -r apply), in log-time order, with their original log-time spacing
divided by R. The schedule is absolute: message k goes out at start + (t_k - t_0) / R on the
steady clock, so sleep errors do not accumulate. Publishers use the recorded publishers' QoS
(reliability and durability when they all agree, else reliable/volatile) with a deep queue.

Start-up: after creating the publishers bag_play waits --delay seconds (default 0.5) so that
subscribers already running are discovered; with --wait-for-subscribers it first waits, up to
TIMEOUT seconds (default 10), until every publisher it created has at least one subscriber.

--clock [HZ] publishes rosgraph_msgs/Clock on /clock at HZ (default 40) carrying the bag's
time (log time of the replay position), as `ros2 bag play --clock` does; a /clock topic
recorded in the bag is then not replayed. --loop replays until interrupted. At the end bag_play
waits (up to 2 s) for reliable subscribers to acknowledge, then exits 0. A bag that cannot be
read or a --topics name not in it: one-line error on stderr, exit status 1.

--by-stamp times the replay by the messages' own stamps instead of their log times: message k
goes out (stamp_k - stamp_0) / R after message 0, in the bag's log-time order; a stamp that
goes back (a restarted simulator) continues the schedule without a pause. Every replayed topic
must be stamped (header.stamp, or a leading builtin_interfaces/Time as rosgraph_msgs/Clock),
else a one-line error; --clock then publishes the stamps' time. A lockstep run, recorded at the
pace of its round trips, is so replayed at its simulated time (T per state).

Lockstep replay (--wait-for ANSWER): re-running a controller on a recorded run state for state.
After each message of the STATES topic (--wait-after, default joint_states) bag_play waits for
one message on ANSWER (e.g. effort_controller/commands, resolved in bag_play's namespace) before
it sends anything else. Waiting pauses the playback (the schedule and --clock resume where they
were, as `ros2 bag play`'s pause does), so the recorded spacing / R is the least time between
two messages and a controller is never sent a state before it answered the last one; --rate
1000 replays as fast as the answers come. A state not answered within 0.2 s is re-sent (as
arm_sim re-sends in lockstep: smc_controller answers a stamp once and counts re-sends as
duplicates); after --wait-timeout S (default 1) bag_play counts it unanswered, warns and goes
on. Answers are counted, not matched: ANSWER must not be replayed from the bag (refused), and
a controller that publishes on its own (a state_timeout stop command) would be taken for an
answer -- give it ``use_sim_time`` or a large state_timeout. Before the first message bag_play
waits (up to the --wait-for-subscribers TIMEOUT, default 10 s) for a publisher of ANSWER and a
subscriber of STATES; without a publisher of ANSWER: one-line error, exit status 1. With
--loop each pass starts again from the first stamp, older than the last answered one:
smc_controller drops it until its state_timeout passes on its clock (wall time; never with
``use_sim_time``, whose clock stands still while bag_play waits), its stop command is then
counted as the answer, and the next state starts a new motion (a restarted plant).
"""
from __future__ import annotations

import argparse
import signal
import struct
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from ..bag import definitions
from ..bag.errors import BagError
from ..bag.metadata import parse_qos_profiles
from ..bag.reader import CLOCK, Bag, read_bag
from .dds import load_profile

QUEUE_DEPTH = 1000
CLOCK_TOPIC = '/clock'
RESEND_PERIOD = 0.2  # s: an unanswered state is sent again this often (arm_sim's lockstep re-send)
WARN_EVERY = 2.0  # s: unanswered states are warned about at most this often


def playback_qos(offered_qos_profiles: str) -> QoSProfile:
    """Publisher QoS from the recorded publishers' offers (rosbag2's adapt_offer rule)."""
    reliability, durability = ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE
    try:
        profiles = parse_qos_profiles(offered_qos_profiles)
    except BagError:
        profiles = []
    rel = {str(p.get('reliability', '')) for p in profiles if isinstance(p, dict)}
    dur = {str(p.get('durability', '')) for p in profiles if isinstance(p, dict)}
    if rel == {'best_effort'}:
        reliability = ReliabilityPolicy.BEST_EFFORT
    if dur == {'transient_local'}:
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                      reliability=reliability, durability=durability)


STAMP_TYPES = ('std_msgs/Header', 'builtin_interfaces/Time')  # a leading field bearing a stamp


class PlayError(ValueError):
    """A replay that cannot start as asked (one line, exit status 1)."""


def stamp_ns(data: bytes) -> int:
    """The stamp [ns] of a serialized message whose first field is a std_msgs/Header or a
    builtin_interfaces/Time: int32 sec, uint32 nanosec right after the 4-byte CDR
    encapsulation (its second byte: 1 little endian, 0 big endian)."""
    if len(data) < 12:
        raise BagError(f'a message of {len(data)} bytes holds no stamp')
    sec, nanosec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog='bag_play', description='Replay a rosbag2 MCAP bag with its original timing.')
    ap.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or an .mcap file')
    ap.add_argument('--rate', '-r', type=float, default=1.0,
                    help='playback speed factor (default 1.0)')
    ap.add_argument('--loop', '-l', action='store_true', help='replay until interrupted')
    ap.add_argument('--topics', nargs='+', metavar='TOPIC',
                    help='replay only these topics (default: all)')
    ap.add_argument('--clock', nargs='?', type=float, const=40.0, default=None, metavar='HZ',
                    help='publish /clock from the bag time at HZ (default 40 when given)')
    ap.add_argument('--delay', type=float, default=0.5, metavar='S',
                    help='seconds to wait before the first message (default 0.5)')
    ap.add_argument('--wait-for-subscribers', nargs='?', type=float, const=10.0, default=None,
                    metavar='TIMEOUT',
                    help='first wait (up to TIMEOUT s, default 10) for a subscriber on '
                         'every replayed topic')
    ap.add_argument('--by-stamp', action='store_true',
                    help="time the replay by the messages' header stamps instead of their log "
                         'times (every replayed topic must be stamped)')
    ap.add_argument('--wait-for', metavar='ANSWER', default=None,
                    help='lockstep: after each message of --wait-after, wait for one message '
                         'on ANSWER (e.g. effort_controller/commands) before the next')
    ap.add_argument('--wait-after', metavar='STATES', default='joint_states',
                    help='with --wait-for: the replayed topic whose messages wait for an '
                         'answer (default joint_states)')
    ap.add_argument('--wait-timeout', type=float, default=1.0, metavar='S',
                    help='with --wait-for: count a state unanswered after S s (re-sent every '
                         f'{RESEND_PERIOD:g} s until then) and go on (default 1)')
    args = ap.parse_args(argv)
    if not args.rate > 0:
        ap.error('--rate must be positive')
    if not args.wait_timeout > 0:
        ap.error('--wait-timeout must be positive')
    if args.clock is not None and not args.clock > 0:
        ap.error('--clock HZ must be positive')
    if args.delay < 0:
        ap.error('--delay must not be negative')
    return args


class Player:
    def __init__(self, node, bag: Bag, args, stop: threading.Event):
        self.node = node
        self.bag = bag
        self.args = args
        self.stop = stop
        self.log = node.get_logger()
        if args.topics:
            self.topics = []
            for t in args.topics:
                full = bag.topic(t)
                if full not in self.topics:
                    self.topics.append(full)
        else:
            self.topics = list(bag.topics)
        if args.clock is not None and CLOCK_TOPIC in self.topics and \
                bag.topics[CLOCK_TOPIC].type == CLOCK:
            self.topics.remove(CLOCK_TOPIC)
            self.log.warning('--clock given: the recorded /clock is not replayed')
        self.pubs = {}
        for t in self.topics:
            info = bag.topics[t]
            cls = definitions.message_class(info.type)
            if args.by_stamp and next(iter(cls.get_fields_and_field_types().values()),
                                      None) not in STAMP_TYPES:
                raise PlayError(f'--by-stamp: {t} [{info.type}] has no header stamp; replay '
                                f'stamped topics only (--topics ...)')
            self.pubs[t] = node.create_publisher(cls, t, playback_qos(info.offered_qos_profiles))
        self.clock_pub = None
        if args.clock is not None:
            from rosgraph_msgs.msg import Clock
            self._clock_cls = Clock
            self.clock_pub = node.create_publisher(
                Clock, CLOCK_TOPIC, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.count = sum(bag.topics[t].count for t in self.topics)
        # lockstep (--wait-for): the states that wait, the answers they wait for
        self.paced = self.answer_topic = self._answer_sub = None
        self._answers = 0
        self._cond = threading.Condition()
        self._spinner = None
        self.states = self.answered = self.unanswered = self.resent = 0
        if args.wait_for is not None:
            self.paced = bag.topic(args.wait_after)
            if self.paced not in self.topics:
                raise PlayError(f'--wait-after {args.wait_after}: {self.paced} is not replayed '
                                f'(replayed: {", ".join(self.topics)})')
            self.answer_topic = node.resolve_topic_name(args.wait_for)
            if self.answer_topic in self.topics or (self.clock_pub is not None
                                                    and self.answer_topic == CLOCK_TOPIC):
                raise PlayError(f'--wait-for {args.wait_for}: {self.answer_topic} is replayed '
                                f'from the bag too, and bag_play would take its own messages '
                                f'for answers; leave it out (--topics {self.paced} ...)')

    # -------------------------------------------------------------- waiting

    def sleep(self, seconds: float) -> bool:
        """Sleeps, waking early on stop; returns False if stopped."""
        end = time.monotonic() + seconds
        while not self.stop.is_set():
            left = end - time.monotonic()
            if left <= 0:
                return True
            time.sleep(min(left, 0.05))
        return False

    def wait_for_subscribers(self, timeout: float) -> bool:
        pubs = list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else [])
        deadline = time.monotonic() + timeout
        while not self.stop.is_set():
            missing = [p.topic_name for p in pubs if p.get_subscription_count() < 1]
            if not missing:
                return True
            if time.monotonic() > deadline:
                self.log.warning(f'no subscriber after {timeout:g} s on: {", ".join(missing)}')
                return True
            time.sleep(0.02)
        return False

    # -------------------------------------------------------------- lockstep answers

    def subscribe_answers(self, timeout: float) -> None:
        """--wait-for: subscribe to the answer topic (its type and QoS from its publishers, as
        mcap_recorder does), spin it in a thread, and wait for the states' subscriber."""
        from .executor import make_executor
        from .mcap_recorder import adapted_qos
        node, topic = self.node, self.answer_topic
        deadline = time.monotonic() + timeout
        infos = node.get_publishers_info_by_topic(topic)
        while not infos:
            if self.stop.is_set():
                return
            if time.monotonic() > deadline:
                raise PlayError(f'--wait-for {topic}: no publisher after {timeout:g} s '
                                f'(is the controller running?)')
            time.sleep(0.02)
            infos = node.get_publishers_info_by_topic(topic)
        type_name = sorted({i.topic_type for i in infos})[0]
        cls = definitions.message_class(type_name)
        self._answer_sub = node.create_subscription(
            cls, topic, self._on_answer,
            adapted_qos([i for i in infos if i.topic_type == type_name]), raw=True)
        executor = make_executor(node)

        def spin():
            while not self.stop.is_set() and self._spinner is not None:
                executor.spin_once(timeout_sec=0.05)
            executor.shutdown()
        self._spinner = threading.Thread(target=spin, name='bag_play-answers', daemon=True)
        self._spinner.start()
        paced = self.pubs[self.paced]
        while not self.stop.is_set():
            ready = (self._answer_sub.get_publisher_count() > 0
                     and paced.get_subscription_count() > 0)
            if ready:
                break
            if time.monotonic() > deadline:
                self.log.warning(f'no subscriber of {self.paced} after {timeout:g} s; '
                                 'playing (states are re-sent until answered)')
                break
            time.sleep(0.02)
        self.log.info(f'lockstep: each message of {self.paced} waits for one on {topic} '
                      f'[{type_name}]')

    def _on_answer(self, data) -> None:
        with self._cond:
            self._answers += 1
            self._cond.notify_all()

    def await_answer(self, pub, data: bytes, before: int) -> None:
        """Waits for an answer past `before`, re-sending `data` every RESEND_PERIOD; gives up
        after --wait-timeout (counted, warned)."""
        self.states += 1
        start = time.monotonic()
        deadline = start + self.args.wait_timeout
        resend = start + RESEND_PERIOD
        while not self.stop.is_set():
            with self._cond:
                now = time.monotonic()
                if self._answers <= before and now < min(deadline, resend):
                    self._cond.wait(min(min(deadline, resend) - now, 0.05))
                if self._answers > before:
                    self.answered += 1
                    return
            now = time.monotonic()
            if now >= deadline:
                break
            if now >= resend:
                pub.publish(data)
                self.resent += 1
                resend = now + RESEND_PERIOD
        if self.stop.is_set():
            return
        self.unanswered += 1
        self.log.warning(f'no answer on {self.answer_topic} within {self.args.wait_timeout:g} '
                         f's to message {self.states} of {self.paced}; going on '
                         f'({self.unanswered} unanswered so far)',
                         throttle_duration_sec=WARN_EVERY)

    def answer_summary(self) -> str:
        return (f'; {self.answered} of {self.states} messages of {self.paced} answered on '
                f'{self.answer_topic} ({self.unanswered} not within '
                f'{self.args.wait_timeout:g} s, {self.resent} re-sent)')

    # -------------------------------------------------------------- playing

    def publish_clock(self, bag_ns: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        self.clock_pub.publish(msg)

    def play_once(self) -> int:
        rate = self.args.rate
        first = None
        sent = 0
        period = 1.0 / self.args.clock if self.clock_pub else None
        start = time.monotonic()
        next_tick = start
        records = self.bag.records(self.topics)
        by_stamp = self.args.by_stamp
        last = None
        for rec in records:
            key = stamp_ns(rec.data) if by_stamp else rec.log_time_ns
            if first is None:
                first = last = key
                if self.clock_pub:
                    self.publish_clock(first)
                    next_tick = start + period
            if key < last:  # a stamp went back (a restart): go on from here, no pause
                first += key - last
            last = key
            due = start + (key - first) * 1e-9 / rate
            while not self.stop.is_set():
                now = time.monotonic()
                if period and next_tick <= now and next_tick <= due:
                    self.publish_clock(first + int((next_tick - start) * rate * 1e9))
                    next_tick += period
                    continue
                if now >= due:
                    break
                wake = min(due, next_tick) if period else due
                time.sleep(min(max(wake - now, 0.0), 0.05))
            if self.stop.is_set():
                break
            pub = self.pubs[rec.topic]
            if rec.topic == self.paced:
                before = self._answers  # (before the publish: the answer may come at once)
                pub.publish(rec.data)
                waited = time.monotonic()
                self.await_answer(pub, rec.data, before)
                # the wait pauses the playback: the schedule and the clock resume from here
                waited = time.monotonic() - waited
                start += waited
                next_tick += waited
            else:
                pub.publish(rec.data)
            sent += 1
        if self.clock_pub and first is not None and not self.stop.is_set():
            self.publish_clock(first + int((time.monotonic() - start) * rate * 1e9))
        return sent

    def finish(self) -> None:
        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=2.0))
        self.stop_answers()

    def stop_answers(self) -> None:
        spinner, self._spinner = self._spinner, None
        if spinner is not None:
            spinner.join(timeout=5.0)


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        bag = read_bag(args.bag)
    except (BagError, OSError) as exc:
        print(f'bag_play: error: {exc}', file=sys.stderr)
        return 1
    dds_line = load_profile('bag_play')  # TVSL_DDS_PROFILE (nodes/dds.py), as every node
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = rclpy.create_node('bag_play')
    node.get_logger().info(dds_line)
    code = 0
    player = None
    try:
        player = Player(node, bag, args, stop)
        log = node.get_logger()
        first, last = bag.time_range(player.topics)
        span = (last - first) * 1e-9
        log.info(f'playing {args.bag}: {player.count} messages on {len(player.topics)} '
                 f'topics, {span:.3f} s of log time at rate {args.rate:g}'
                 + (', timed by header stamps' if args.by_stamp else '')
                 + (f', /clock at {args.clock:g} Hz' if player.clock_pub else ''))
        ready = True
        if args.wait_for_subscribers is not None:
            ready = player.wait_for_subscribers(args.wait_for_subscribers)
        if ready and args.wait_for is not None:
            player.subscribe_answers(10.0 if args.wait_for_subscribers is None
                                     else args.wait_for_subscribers)
        if ready and player.sleep(args.delay):
            loops = 0
            while not stop.is_set():
                t0 = time.monotonic()
                sent = player.play_once()
                loops += 1
                log.info(f'played {sent} messages in {time.monotonic() - t0:.3f} s'
                         + (f' (loop {loops})' if args.loop else '')
                         + (player.answer_summary() if player.paced else ''))
                if not args.loop or sent == 0:
                    break
        player.finish()
    except (BagError, PlayError) as exc:
        print(f'bag_play: error: {exc}', file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        pass
    finally:
        if player is not None:
            player.stop_answers()
        node.destroy_node()
        rclpy.try_shutdown()
        bag.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


if __name__ == '__main__':
    sys.exit(main())
