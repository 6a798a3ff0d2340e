"""The nodes' lean hot path: a spin loop over the entities that carry the data, CDR codecs for
the three message types on it, the package's Fast DDS profile, and a timing probe.

Why: rclpy's ``SingleThreadedExecutor`` rebuilds a wait set over every entity of a node (its 7
parameter and type-description services, QoS event handlers, timers) and makes a task per
callback -- about 0.5 ms of Python per call on the benchmark machine -- and rclpy's message
conversion costs 17 us to take a JointState and 6 us to publish one. A lockstep step of the
pipeline is three or more such calls and five publishes (BENCHMARKS.md, "Lockstep through
DDS"). Here:

* :class:`LeanExecutor` waits on one wait set of the data subscriptions (every subscription
  whose type has a codec below, and every raw one), the node's timers and its services; it
  takes serialized messages until each subscription is drained, decodes them and calls the
  subscription's own callback, and calls ready timers directly. rclpy's executor runs only
  when a service request is ready, and once a second for the rest (QoS events). Nothing of
  the nodes' logic changes: the callbacks see objects with the same fields
  (``header.stamp`` is a real ``builtin_interfaces/Time``, arrays are ``array('d')`` as rclpy
  gives them).
* :func:`publisher` wraps a publisher so that ``publish(msg)`` serializes JointState,
  Float64MultiArray and Clock with a precomputed ``struct`` layout and publishes the bytes.
  Every new layout (names, array lengths, frame_id) is checked once against rclpy's own
  deserializer; a layout it cannot prove, or a MultiArray with a non-empty ``layout.dim``,
  goes through ``rclpy.serialization`` as before.
* :func:`state_qos`: smc_controller's joint_states subscription best effort (why it is safe:
  its docstring).
* :func:`apply_dds_profile` points Fast DDS at ``fastdds.xml`` of this package (loopback-only
  UDP and shared memory, quick participant announcements, no per-sample acknowledgement
  traffic; the reasons are in the file), unless the user has a profile of their own.
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST still applies: rmw_fastrtps sets the discovery
  locators and initial peers on top of the profile.
* :func:`make_executor` also sets a 1 us timer slack (timed waits end on time, not up to
  50 us late) and freezes the heap built so far out of the garbage collector's reach.

Switches (environment, read at start-up):

``TVSL_EXECUTOR``    ``lean`` (default) or ``default``: rclpy's SingleThreadedExecutor, rclpy's
                     message conversion, a reliable joint_states subscription -- the nodes as
                     they were before this module (the benchmark's baseline; mcap_recorder's
                     writer thread stays).
``TVSL_DDS_PROFILE`` unset: this package's fastdds.xml; ``none``: Fast DDS defaults; else a
                     path. An already set ``FASTRTPS_DEFAULT_PROFILES_FILE`` always wins.
``TVSL_TIMING_FILE`` arm_sim writes its publish and command-receipt times (monotonic ns) to
                     this .npz at exit (the benchmark's latency figure); unset: nothing kept.
"""
from __future__ import annotations

import gc
import os
import struct
import time
from array import array
from pathlib import Path

EXECUTOR_ENV = 'TVSL_EXECUTOR'
PROFILE_ENV = 'TVSL_DDS_PROFILE'
TIMING_ENV = 'TVSL_TIMING_FILE'
FASTDDS_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE = Path(__file__).with_name('fastdds.xml')

SLOW_PERIOD = 1.0  # s: rclpy's executor looks at the rest (QoS events, guards) this often

_ENC = b'\x00\x01\x00\x00'  # CDR little endian, no options
_U32 = struct.Struct('<I').unpack_from
_STAMP = struct.Struct('<iII').unpack_from  # sec, nanosec, length of the next string


def executor_kind() -> str:
    kind = os.environ.get(EXECUTOR_ENV, '').strip().lower() or 'lean'
    if kind not in ('lean', 'default'):
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: expected lean or default')
    return kind


def lean_enabled() -> bool:
    return executor_kind() == 'lean'


def apply_dds_profile(env=None):
    """Set FASTRTPS_DEFAULT_PROFILES_FILE for this process (before rclpy.init); the path or None.

    The user's own FASTRTPS_DEFAULT_PROFILES_FILE is left alone; TVSL_DDS_PROFILE=none keeps
    Fast DDS's defaults; TVSL_DDS_PROFILE=PATH uses that file.
    """
    env = os.environ if env is None else env
    if env.get(FASTDDS_ENV):
        return env[FASTDDS_ENV]
    choice = env.get(PROFILE_ENV, '').strip()
    if choice.lower() == 'none':
        return None
    path = choice or str(PROFILE)
    env[FASTDDS_ENV] = path
    return path


def fine_timer_slack(ns: int = 1000) -> bool:
    """Timer slack of the calling thread (and of threads it starts later) to `ns` (Linux;
    default 50 us): timed waits -- arm_sim's real-time deadlines, a zero-timeout rcl_wait --
    end when asked instead of up to 50 us later. False where prctl is not available."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, ctypes.c_ulong(ns), 0, 0, 0) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False


def freeze_heap() -> None:
    """Move everything allocated so far out of the collector's reach (no multi-ms gen-2 pauses
    over the modules' objects on the hot path); the nodes call it once set up."""
    gc.collect()
    gc.freeze()


# ============================================================== CDR codecs

def _pad(p: int, align: int) -> int:
    """Padding before a field of `align` bytes at byte `p` of the buffer (payload starts at 4)."""
    return (-(p - 4)) % align


class _Header:
    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp, frame_id):
        self.stamp = stamp
        self.frame_id = frame_id


class JointStateView:
    """What a callback reads of a sensor_msgs/JointState (same field types as rclpy gives)."""

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')


class Float64MultiArrayView:
    """std_msgs/Float64MultiArray with an empty ``layout.dim`` (``layout`` built on access)."""

    __slots__ = ('data', '_offset')

    @property
    def layout(self):
        from std_msgs.msg import MultiArrayLayout
        return MultiArrayLayout(data_offset=self._offset)


def _doubles(b, p: int):
    """A CDR sequence<float64> at p: (array('d'), end)."""
    p += _pad(p, 4)
    n = _U32(b, p)[0]
    p += 4
    out = array('d')
    if n:
        p += _pad(p, 8)
        end = p + 8 * n
        if end > len(b):
            raise ValueError('truncated')
        out.frombytes(b[p:end])
        p = end
    return out, p


def _string(b, p: int):
    p += _pad(p, 4)
    n = _U32(b, p)[0]
    p += 4
    end = p + n
    if n == 0 or end > len(b) or b[end - 1] != 0:
        raise ValueError('bad string')
    return b[p:end - 1].decode(), end


class _Decoders:
    """Raw CDR -> view; anything unusual goes through rclpy's deserializer (exact errors)."""

    def __init__(self):
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        self.Time, self.Clock = Time, Clock
        self.by_type = {JointState: self.joint_state, Float64MultiArray: self.float64_array,
                        Clock: self.clock}

    @staticmethod
    def _slow(b, msg_type):
        from rclpy.serialization import deserialize_message
        return deserialize_message(b, msg_type)

    def joint_state(self, b):
        try:
            if b[:2] != b'\x00\x01':
                raise ValueError('not little-endian CDR')
            sec, nsec, n = _STAMP(b, 4)
            end = 16 + n
            if n == 0 or end > len(b) or b[end - 1] != 0:
                raise ValueError('bad frame_id')
            frame = b[16:end - 1].decode()
            p = end + _pad(end, 4)
            count = _U32(b, p)[0]
            p += 4
            names = []
            for _ in range(count):
                s, p = _string(b, p)
                names.append(s)
            pos, p = _doubles(b, p)
            vel, p = _doubles(b, p)
            eff, p = _doubles(b, p)
        except (ValueError, struct.error, IndexError, UnicodeDecodeError):
            from sensor_msgs.msg import JointState
            return self._slow(b, JointState)
        v = JointStateView()
        v.header = _Header(self.Time(sec=sec, nanosec=nsec), frame)
        v.name, v.position, v.velocity, v.effort = names, pos, vel, eff
        return v

    def float64_array(self, b):
        try:
            if b[:2] != b'\x00\x01' or _U32(b, 4)[0] != 0:
                raise ValueError('not little-endian CDR or a non-empty layout')
            offset = _U32(b, 8)[0]
            data, _ = _doubles(b, 12)
        except (ValueError, struct.error, IndexError):
            from std_msgs.msg import Float64MultiArray
            return self._slow(b, Float64MultiArray)
        v = Float64MultiArrayView()
        v.data, v._offset = data, offset
        return v

    def clock(self, b):
        if len(b) < 12 or b[:2] != b'\x00\x01':
            return self._slow(b, self.Clock)
        sec, nsec = struct.unpack_from('<iI', b, 4)
        return self.Clock(clock=self.Time(sec=sec, nanosec=nsec))


class _Encoders:
    """Message object -> CDR bytes, one precomputed struct per layout, each proven once."""

    def __init__(self):
        from rclpy.serialization import deserialize_message, serialize_message
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        self._ser, self._deser = serialize_message, deserialize_message
        self.by_type = {JointState: self.joint_state, Float64MultiArray: self.float64_array,
                        Clock: self.clock}
        self._js = {}  # layout key -> (Struct, constant blocks) or None (not provable)
        self._f64 = {}
        self._clock = struct.Struct('<4siI')

    # -------------------------------------------------------------- JointState
    @staticmethod
    def _js_layout(frame: str, names, n_p: int, n_v: int, n_e: int):
        """Struct format and the constant byte blocks between the variable fields."""
        buf = bytearray(12)  # encapsulation, sec, nanosec: the variable head

        def align(a: int) -> None:
            buf.extend(bytes(_pad(len(buf), a)))

        def string(s: str) -> None:
            align(4)
            raw = s.encode() + b'\x00'
            buf.extend(struct.pack('<I', len(raw)) + raw)

        def seq_head(n: int) -> None:
            align(4)
            buf.extend(struct.pack('<I', n))
            if n:
                align(8)

        string(frame)
        align(4)
        buf.extend(struct.pack('<I', len(names)))
        for s in names:
            string(s)
        seq_head(n_p)
        blocks = [bytes(buf[12:])]
        for before, n in ((n_p, n_v), (n_v, n_e)):
            buf.extend(bytes(8 * before))
            start = len(buf)
            seq_head(n)
            blocks.append(bytes(buf[start:]))
        fmt = (f'<4siI{len(blocks[0])}s{n_p}d{len(blocks[1])}s{n_v}d'
               f'{len(blocks[2])}s{n_e}d')
        return struct.Struct(fmt), blocks

    def joint_state(self, msg):
        h = msg.header
        st = h.stamp
        pos, vel, eff = msg.position, msg.velocity, msg.effort
        key = (h.frame_id, tuple(msg.name), len(pos), len(vel), len(eff))
        entry = self._js.get(key)
        if entry is None:
            entry = self._js[key] = self._prove_js(key, msg)
        if entry is False:
            return self._ser(msg)
        s, (b0, b1, b2) = entry
        return s.pack(_ENC, st.sec, st.nanosec, b0, *pos, b1, *vel, b2, *eff)

    def _prove_js(self, key, msg):
        from sensor_msgs.msg import JointState
        try:
            s, blocks = self._js_layout(*key)
            st = msg.header.stamp
            b0, b1, b2 = blocks
            raw = s.pack(_ENC, st.sec, st.nanosec, b0, *msg.position, b1, *msg.velocity, b2,
                         *msg.effort)
            back = self._deser(raw, JointState)
            ok = (back.header.stamp == st and back.header.frame_id == key[0]
                  and list(back.name) == list(key[1])
                  and list(back.position) == list(msg.position)
                  and list(back.velocity) == list(msg.velocity)
                  and list(back.effort) == list(msg.effort))
            return (s, blocks) if ok else False
        except Exception:  # noqa: BLE001 -- not provable: rclpy serializes this layout
            return False

    # -------------------------------------------------------------- Float64MultiArray
    def float64_array(self, msg):
        data = msg.data
        lay = msg.layout
        if lay.dim:
            return self._ser(msg)
        n = len(data)
        s = self._f64.get(n)
        if s is None:
            s = self._f64[n] = self._prove_f64(msg)
        if s is False:
            return self._ser(msg)
        return s.pack(_ENC, 0, lay.data_offset, n, *data)

    def _prove_f64(self, msg):
        from std_msgs.msg import Float64MultiArray
        n = len(msg.data)
        s = struct.Struct(f'<4sIII{"4x" if n else ""}{n}d')
        try:
            raw = s.pack(_ENC, 0, msg.layout.data_offset, n, *msg.data)
            back = self._deser(raw, Float64MultiArray)
            ok = (list(back.data) == list(msg.data) and not back.layout.dim
                  and back.layout.data_offset == msg.layout.data_offset)
            return s if ok else False
        except Exception:  # noqa: BLE001
            return False

    # -------------------------------------------------------------- Clock
    def clock(self, msg):
        c = msg.clock
        return self._clock.pack(_ENC, c.sec, c.nanosec)


_decoders = None
_encoders = None


def decoders() -> _Decoders:
    global _decoders
    if _decoders is None:
        _decoders = _Decoders()
    return _decoders


def encoders() -> _Encoders:
    global _encoders
    if _encoders is None:
        _encoders = _Encoders()
    return _encoders


# ============================================================== publishing

class FastPublisher:
    """A Publisher whose ``publish(msg)`` sends bytes serialized by :class:`_Encoders`.

    Everything else (get_subscription_count, wait_for_all_acked, topic_name, ...) is the
    wrapped publisher's.
    """

    def __init__(self, pub, encode):
        self._pub = pub
        self._encode = encode
        self._raw = pub.handle.publish_raw

    def publish(self, msg) -> None:
        if isinstance(msg, bytes):
            self._raw(msg)
        else:
            self._raw(self._encode(msg))

    def __getattr__(self, name):
        return getattr(self._pub, name)


def publisher(pub):
    """`pub` unchanged (TVSL_EXECUTOR=default, or a type without codec), else a FastPublisher."""
    if not lean_enabled():
        return pub
    encode = encoders().by_type.get(pub.msg_type)
    return pub if encode is None else FastPublisher(pub, encode)


def state_qos():
    """The QoS of smc_controller's joint_states subscription: depth 1, best effort (lean), or
    reliable as before (TVSL_EXECUTOR=default).

    Best effort takes the per-sample acknowledgement machinery of a reliable reader off the
    hot path (the writer's NACK-suppression timer restarted per sample and its event thread
    woken, heartbeats answered with ACKNACKs). Nothing that depth 1 promised is lost: a reliable
    depth-1 reader also only ever gets the newest state; a state lost in transport is re-sent by
    arm_sim in lockstep (after 0.2 s) and superseded by the next one in real time. A best-effort
    subscription matches reliable and best-effort publishers alike (joint_state_broadcaster is
    reliable). arm_sim's command subscription stays reliable: in lockstep a lost command would
    not be asked for again (the controller answers each stamp once).
    """
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    if not lean_enabled():
        return QoSProfile(depth=1)
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


# ============================================================== spinning

def _never_group():
    from rclpy.callback_groups import CallbackGroup

    class _LeanOnly(CallbackGroup):
        """Entities the lean loop serves; the rclpy executor never waits on them."""

        def can_execute(self, entity) -> bool:
            return False

        def beginning_execution(self, entity) -> bool:
            return False

        def ending_execution(self, entity) -> None:
            pass
    return _LeanOnly()


class LeanExecutor:
    """``spin_once(timeout_sec)`` over the hot subscriptions and the timers of one node.

    One wait set holds the hot subscriptions (a codec's type, or raw), the node's timers and
    its services; a ready subscription is drained (take until empty, each message decoded and
    handed to its callback), a ready timer is called as rclpy's executor calls it. Both are
    moved to a callback group that rclpy's executor never runs. A ready service (a parameter
    request, say) is handed to a plain SingleThreadedExecutor, which also looks at what is
    left -- QoS event handlers, guard conditions -- every `slow_period`. That executor's pass
    costs ~0.5 ms of Python (it rebuilds a wait set over every entity of the node): done 10
    times a second it alone made ~1 % of the steps of a 1 kHz loop late.

    Parameters
    ----------
    node : rclpy.node.Node
    slow_period : float
        at most this long [s] between two looks of rclpy's executor at the other entities.
    batch_window : float
        after a wakeup that took messages, sleep this long [s] before waiting again, so that
        messages arriving close together are taken in one pass (the recorder: fewer wakeups
        per message; 0 for the control loop).
    """

    def __init__(self, node, *, slow_period: float = SLOW_PERIOD, batch_window: float = 0.0):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.impl.implementation_singleton import rclpy_implementation
        from rclpy.subscription import Subscription
        self._rclpy = rclpy_implementation
        self._with_info = Subscription.CallbackType.WithMessageInfo
        self.node = node
        self.context = node.context
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self._slow_period = float(slow_period)
        self._batch = float(batch_window)
        self._group = _never_group()
        self._subs = []    # (pointer, handle, msg_type, decode, subscription, with_info)
        self._timers = []  # (pointer, handle, timer)
        self._services = []  # handles: a ready one is served by rclpy's executor
        self._seen = None
        self._ws = None
        self._next_slow = 0.0
        self.taken = 0  # messages taken by the lean path

    # -------------------------------------------------------------- set-up
    def _refresh(self) -> None:
        node = self.node
        seen = (tuple(node.subscriptions), tuple(node.timers), tuple(node.services))
        if seen == self._seen:
            return
        self._seen = seen
        dec = decoders().by_type
        subs = []
        for sub in seen[0]:
            decode = None if sub.raw else dec.get(sub.msg_type)
            if not sub.raw and decode is None:
                continue  # a type without a codec: the rclpy executor serves it
            sub.callback_group = self._group
            subs.append((sub.handle.pointer, sub.handle, sub.msg_type, decode, sub,
                         getattr(sub, '_callback_type', None) == self._with_info))
        timers = []
        for tmr in seen[1]:
            tmr.callback_group = self._group
            timers.append((tmr.handle.pointer, tmr.handle, tmr))
        self._subs, self._timers = subs, timers
        self._services = [srv.handle for srv in seen[2]]
        self._ws = self._rclpy.WaitSet(len(subs), 0, len(timers), 0, len(self._services), 0,
                                       self.context.handle) if subs or timers else None

    # -------------------------------------------------------------- the loop
    def spin_once(self, timeout_sec: float = 0.05) -> None:
        from rclpy.executors import ExternalShutdownException
        self._refresh()
        ws = self._ws
        if ws is None:
            self._serve_slow(timeout_sec)
            self._next_slow = time.monotonic() + self._slow_period
            return
        wait = min(timeout_sec, max(self._next_slow - time.monotonic(), 0.0))
        ws.clear_entities()
        for entry in self._subs:
            ws.add_subscription(entry[1])
        for entry in self._timers:
            ws.add_timer(entry[1])
        for handle in self._services:
            ws.add_service(handle)
        ws.wait(int(wait * 1e9))
        if not self.context.ok():
            raise ExternalShutdownException()
        took = 0
        ready = ws.get_ready_entities('subscription') if self._subs else None
        if ready:
            for ptr, handle, msg_type, decode, sub, with_info in self._subs:
                if ptr not in ready:
                    continue
                take = handle.take_message
                while True:
                    got = take(msg_type, True)
                    if got is None:
                        break
                    took += 1
                    msg = got[0] if decode is None else decode(got[0])
                    if with_info:
                        sub.callback(msg, got[1])
                    else:
                        sub.callback(msg)
            self.taken += took
        if self._timers:
            ready = ws.get_ready_entities('timer')
            if ready:
                for ptr, handle, tmr in self._timers:
                    # is_timer_ready: rcl reports a cancelled timer as ready (rclpy does this too)
                    if ptr in ready and handle.is_timer_ready():
                        handle.call_timer()
                        tmr.callback()
        if (self._services and ws.get_ready_entities('service')) or \
                time.monotonic() >= self._next_slow:
            self._serve_slow(0.0)
            self._next_slow = time.monotonic() + self._slow_period
        if took and self._batch > 0.0:
            time.sleep(self._batch)

    def _serve_slow(self, timeout_sec: float, limit: int = 20) -> None:
        """Run what the rclpy executor has ready (services, events), up to `limit` callbacks."""
        from rclpy.executors import (ConditionReachedException, ShutdownException,
                                     TimeoutException)
        ex = self.executor
        for i in range(limit):
            try:
                handler, _, _ = ex.wait_for_ready_callbacks(timeout_sec if i == 0 else 0.0)
            except (ShutdownException, TimeoutException, ConditionReachedException):
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()

    def remove_node(self, node) -> None:
        self.executor.remove_node(node)

    def shutdown(self) -> None:
        self.executor.shutdown()


def make_executor(node, **kwargs):
    """LeanExecutor (default) or rclpy's SingleThreadedExecutor (TVSL_EXECUTOR=default; the
    keyword arguments are the LeanExecutor's), with `node` added; both have
    ``spin_once(timeout_sec)``, ``remove_node`` and ``shutdown``."""
    if lean_enabled():
        ex = LeanExecutor(node, **kwargs)
        fine_timer_slack()
        freeze_heap()
        return ex
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    return ex


# ============================================================== timing probe

class Timing:
    """Publish and receipt times (monotonic ns) kept only when TVSL_TIMING_FILE is set."""

    def __init__(self):
        self.path = os.environ.get(TIMING_ENV) or None
        self.published_ns = array('q')
        self.received_ns = array('q')
        if self.path is None:
            self.published = self.received = _nothing

    def published(self) -> None:
        self.published_ns.append(time.monotonic_ns())

    def received(self) -> None:
        self.received_ns.append(time.monotonic_ns())

    def save(self, **extra) -> None:
        if self.path is None:
            return
        import numpy as np
        np.savez(self.path, published_ns=np.frombuffer(self.published_ns, dtype=np.int64),
                 received_ns=np.frombuffer(self.received_ns, dtype=np.int64), **extra)


def _nothing() -> None:
    pass


__all__ = ['EXECUTOR_ENV', 'PROFILE_ENV', 'TIMING_ENV', 'PROFILE', 'executor_kind',
           'lean_enabled', 'apply_dds_profile', 'freeze_heap', 'fine_timer_slack', 'decoders',
           'encoders', 'publisher', 'FastPublisher', 'LeanExecutor', 'make_executor', 'Timing', 'state_qos',
           'JointStateView', 'Float64MultiArrayView']
