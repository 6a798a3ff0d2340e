"""The nodes' lean spin loop, and the TVSL_EXECUTOR switch between it and rclpy's executor.

Why: rclpy's ``SingleThreadedExecutor`` rebuilds a wait set over every entity of a node (its 7
parameter and type-description services, QoS event handlers, timers) and makes a task per
callback -- about 0.5 ms of Python per call on the benchmark machine. A lockstep step of the
pipeline is three or more such calls and five publishes (BENCHMARKS.md, "Lockstep through
DDS"). Here:

* :class:`LeanExecutor` waits on one wait set of the data subscriptions (every subscription
  whose type has a codec in :mod:`.codecs`, and every raw one), the node's timers and its
  services; it takes serialized messages until each subscription is drained, decodes them and
  calls the subscription's own callback, and calls ready timers directly. rclpy's executor
  runs only when a service request is ready, and once a second for the rest (QoS events).
  Nothing of the nodes' logic changes: the callbacks see objects with the same fields.
* :func:`state_qos`: smc_controller's joint_states subscription best effort (why it is safe:
  its docstring).
* :func:`make_executor` also sets a 1 us timer slack (timed waits end on time, not up to
  50 us late) and freezes the heap built so far out of the garbage collector's reach.

The wire codecs and the fast publisher are :mod:`.codecs`, the Fast DDS profile :mod:`.dds`,
arm_sim's timing probe :mod:`.timing`.

Switch (environment, read at start-up):

``TVSL_EXECUTOR``    ``lean`` (default); ``events`` or ``single``: rclpy's own EventsExecutor or
                     SingleThreadedExecutor spins the nodes, everything else as lean (the
                     codecs, the best-effort joint_states, timer slack, frozen heap): the
                     benchmark's measure of what this loop buys (BENCHMARKS.md, "Speed
                     mechanisms"). Under ``events`` mcap_recorder keeps a
                     SingleThreadedExecutor: rclpy 7.1's EventsExecutor fails on its raw
                     subscriptions ("SystemError: null argument to internal routine").
                     ``default``: rclpy's SingleThreadedExecutor, rclpy's message conversion, a
                     reliable joint_states subscription -- the nodes as they were before the
                     lean path.
"""
from __future__ import annotations

import gc
import os
import time

EXECUTOR_ENV = 'TVSL_EXECUTOR'
EXECUTOR_KINDS = ('lean', 'events', 'single', 'default')

SLOW_PERIOD = 1.0  # s: rclpy's executor looks at the rest (QoS events, guards) this often
# s: while messages keep coming, passes that only take; the timers (arm_sim's 50 ms re-send
# check, 1 s diagnostics) and the services are looked at least this often
FULL_PASS_PERIOD = 0.005


def executor_kind() -> str:
    kind = os.environ.get(EXECUTOR_ENV, '').strip().lower() or 'lean'
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: expected one of {", ".join(EXECUTOR_KINDS)}')
    return kind


def lean_enabled() -> bool:
    """The lean message path (codecs, best-effort joint_states): every kind but default."""
    return executor_kind() != 'default'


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
    node : rclpy.node.Node or list of them
        several nodes of one context (the composed pipeline) share the one wait set.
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
        # several nodes of one context (nodes/compose.py): one wait set over all of them
        self.nodes = list(node) if isinstance(node, (list, tuple)) else [node]
        self.node = self.nodes[0]
        self.context = self.node.context
        self.executor = SingleThreadedExecutor(context=self.context)
        for each in self.nodes:
            self.executor.add_node(each)
        self._slow_period = float(slow_period)
        self._batch = float(batch_window)
        self._group = _never_group()
        self._subs = []    # (pointer, handle, msg_type, decode, subscription, with_info)
        self._timers = []  # (pointer, handle, timer)
        self._services = []  # handles: a ready one is served by rclpy's executor
        self._seen = None
        self._ws = None
        self._next_slow = 0.0
        self._hot = False  # the last pass took messages: the next one takes before waiting
        self._next_full = 0.0
        self.taken = 0  # messages taken by the lean path

    # -------------------------------------------------------------- set-up
    def _refresh(self) -> None:
        # rclpy's Node keeps its entities in these lists (its properties are generators: a
        # tuple of them costs a Python frame per entity, and this runs every pass)
        seen = tuple((tuple(n._subscriptions), tuple(n._timers), tuple(n._services))
                     for n in self.nodes)
        if seen == self._seen:
            return
        self._seen = seen
        seen = [[e for per_node in seen for e in per_node[i]] for i in range(3)]
        from .codecs import decoders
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
        if self._hot and time.monotonic() < self._next_full:
            # the last pass took messages: take again before paying for a wait set (~40-60
            # us of rcl_wait here). In one process (nodes/compose.py) a callback's publish is
            # already in the next node's reader; across processes the next message is often
            # there too. A full pass (timers, services) still runs every FULL_PASS_PERIOD.
            took = self._take(None)
            if took:
                self.taken += took
                if self._batch > 0.0:
                    time.sleep(self._batch)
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
        self._next_full = time.monotonic() + FULL_PASS_PERIOD
        took = 0
        ready = ws.get_ready_entities('subscription') if self._subs else None
        if ready:
            took = self._take(ready)
            self.taken += took
        self._hot = took > 0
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

    def _take(self, ready) -> int:
        """Drain the subscriptions in `ready` (pointers; None: every one) into their
        callbacks, in the order of the nodes; the number of messages taken. Once a callback
        ran, the later subscriptions are tried too: it may have published to one of them in
        this process (the controller's command to arm_sim, nodes/compose.py)."""
        took = 0
        for ptr, handle, msg_type, decode, sub, with_info in self._subs:
            if not took and ready is not None and ptr not in ready:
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
        return took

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

    def add_node(self, node) -> None:
        """Serve `node` too, after the others (its subscriptions are taken last in a pass)."""
        self.nodes.append(node)
        self.executor.add_node(node)
        self._seen = None

    def remove_node(self, node) -> None:
        self.executor.remove_node(node)
        if node in self.nodes:
            self.nodes.remove(node)
            self._seen = None  # the next spin rebuilds the wait set without it

    def shutdown(self) -> None:
        self.executor.shutdown()


def make_executor(node, **kwargs):
    """The executor TVSL_EXECUTOR names (see the module; the keyword arguments are the
    LeanExecutor's), with `node` (one, or a list) added; every kind has
    ``spin_once(timeout_sec)``, ``remove_node`` and ``shutdown``."""
    kind = executor_kind()
    nodes = list(node) if isinstance(node, (list, tuple)) else [node]
    if kind == 'lean':
        ex = LeanExecutor(node, **kwargs)
    else:
        from rclpy.executors import SingleThreadedExecutor
        # the recorder subscribes raw, which EventsExecutor does not take (see the module)
        recorder = any(type(n).__name__ == 'McapRecorder' for n in nodes)  # also as __main__
        if kind == 'events' and not recorder:
            from rclpy.experimental import EventsExecutor
            ex = EventsExecutor(context=nodes[0].context)
        else:
            ex = SingleThreadedExecutor(context=nodes[0].context)
        for each in nodes:
            ex.add_node(each)
        if kind == 'default':
            return ex
    fine_timer_slack()
    freeze_heap()
    return ex


__all__ = ['EXECUTOR_ENV', 'EXECUTOR_KINDS', 'executor_kind', 'lean_enabled', 'freeze_heap', 'fine_timer_slack',
           'LeanExecutor', 'make_executor', 'state_qos']
