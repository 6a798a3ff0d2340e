"""Managed (lifecycle) node plumbing for smc_controller: transitions that log their errors,
start-up activation, a publish that waits for its acknowledgement, and `Managed`: the
transition callbacks and the stop command of a node on every way out.

rclpy's LifecycleNode (rclpy.lifecycle, Jazzy 7.1.6) serves the standard services
``~/change_state``, ``~/get_state``, ``~/get_available_states``, ``~/get_available_transitions``
and ``~/get_transition_graph`` (what ``ros2 lifecycle set|get|list`` call). They are ordinary
services of the node, so the lean executor (nodes/executor.py) waits on them with its other
services and hands a ready one to rclpy's executor, as it does for the parameter services.
rclpy turns an exception in a transition callback into ERROR without a word; :func:`transition`
logs it and answers FAILURE (the node stays where it was), which is what a refused configure
(a bad model, an invalid parameter) should do.

A request for a transition the current state does not have (``configure`` while active,
``activate`` after a failed configure, an unknown id) raised RCLError 'Transition is not
registered' out of rclpy's ``~/change_state`` callback, which ended the process: `Managed`
answers it ``success: false`` with a warning and the node goes on in its state, as rclcpp's
managed nodes do. After the ``shutdown`` transition (finalized: no transition leaves it) the
node is ``done`` and its main() ends, exit 0.
"""
from __future__ import annotations

from lifecycle_msgs.msg import Transition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import TransitionCallbackReturn

from ..core.control.hold import stop_command

# lifecycle_msgs/msg/Transition's ids, for the log: {1: ' (configure)', ...}
_TRANSITION_NAMES = {getattr(Transition, k): f' ({k[len("TRANSITION_"):].lower()})'
                     for k in dir(Transition) if k.startswith('TRANSITION_')}
STOP_FLUSH = 0.5  # s: how long a stop command waits for its subscribers' acknowledgement


class TransitionError(RuntimeError):
    """A start-up transition (autostart) failed; the cause is chained."""


def transition(node, name: str, action) -> TransitionCallbackReturn:
    """Run `action()` as the lifecycle transition `name`: SUCCESS, or FAILURE with the error
    logged (and kept in ``node.transition_error`` for :func:`autostart`)."""
    try:
        action()
    except Exception as exc:  # noqa: BLE001 -- a transition answers, it does not kill the node
        node.transition_error = exc
        if not getattr(node, '_autostarting', False):  # autostart: main() logs it, one line
            node.get_logger().error(f'{name} failed: {exc}')
        return TransitionCallbackReturn.FAILURE
    node.transition_error = None
    return TransitionCallbackReturn.SUCCESS


def autostart(node) -> None:
    """configure then activate, as ``autostart: true`` asks; re-raises a failed step's error
    (a ValueError -- a bad parameter, model or design -- makes the node's main exit 2)."""
    node._autostarting = True
    try:
        for step, trigger in (('configure', node.trigger_configure),
                              ('activate', node.trigger_activate)):
            node.transition_error = None
            if trigger() != TransitionCallbackReturn.SUCCESS:
                exc = node.transition_error
                if isinstance(exc, ValueError):
                    raise exc
                raise TransitionError(f'autostart: {step} failed: {exc}') from exc
    finally:
        node._autostarting = False


def state_label(node) -> str:
    """The node's lifecycle state ('unconfigured', 'inactive', 'active', 'finalized', ...)."""
    return node._state_machine.current_state[1]


def publish_acknowledged(pub, msg, timeout: float = STOP_FLUSH) -> bool:
    """Publish `msg` and wait up to `timeout` [s] until every reliable subscriber acknowledged
    it (a best-effort writer returns at once). True if acknowledged."""
    from rclpy.duration import Duration
    pub.publish(msg)
    try:
        return bool(pub.wait_for_all_acked(Duration(nanoseconds=int(timeout * 1e9))))
    except Exception:  # noqa: BLE001 -- the context may be going away; the message is out
        return False


class Managed:
    """The lifecycle callbacks of smc_controller (a mixin before rclpy's LifecycleNode): each
    runs the node's ``_configure`` / ``_activate`` / ``_deactivate(why)`` / ``_cleanup`` through
    `transition`; and the stop_action command, published on deactivate, shutdown, a state
    timeout and ``destroy_node`` (every way out of main() that Python sees); a change_state
    request invalid for the current state answered ``success: false``; ``done`` once finalized."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        srv = getattr(self, '_service_change_state', None)  # enable_communication_interface
        if srv is not None:
            self._rclpy_change_state = srv.callback
            srv.callback = self._on_change_state

    def _on_change_state(self, req, resp):
        """``~/change_state``: rclpy's own handler for a transition the current state has;
        any other is answered ``success: false`` (logged) and nothing changes."""
        t = req.transition
        state = state_label(self)
        have = self._state_machine.available_transitions  # (id, label, start, ..., goal)
        known = any((t.label == d[1]) if t.label else (t.id == d[0]) for d in have)
        if known:
            try:
                return self._rclpy_change_state(req, resp)
            except _rclpy.RCLError as exc:  # the state machine refused it after all
                why = str(exc).split(', at ')[0]
        else:
            why = 'the state has no such transition'
        asked = f"'{t.label}'" if t.label else f'id {t.id}{_TRANSITION_NAMES.get(t.id, "")}'
        offered = ', '.join(f'{d[1]} (id {d[0]})' for d in have) or 'none'
        self.get_logger().warn(f'refused lifecycle transition {asked} in state {state}: {why};'
                               f' available: {offered}')
        resp.success = False
        return resp

    @property
    def done(self) -> bool:
        """Finalized (the shutdown transition): nothing more can happen; main() ends."""
        return state_label(self) == 'finalized'

    def on_configure(self, state):
        return transition(self, 'configure', self._configure)

    def on_activate(self, state):
        return transition(self, 'activate', self._activate)

    def on_deactivate(self, state):
        return transition(self, 'deactivate', lambda: self._deactivate('deactivate'))

    def on_cleanup(self, state):
        return transition(self, 'cleanup', self._cleanup)

    def on_shutdown(self, state):
        return transition(self, 'shutdown', lambda: self._deactivate('shutdown'))

    def on_error(self, state):
        return transition(self, 'error processing',
                                    lambda: self._deactivate('error'))

    def _publish_stop(self, why: str, *, wait: bool) -> bool:
        """Publish the stop_action command if the last command sent was not one; True if sent.
        `wait`: until the subscribers acknowledged it (at most STOP_FLUSH)."""
        if not self._commanding:
            return False
        accepted = self.params.values  # a stop_action just set counts, even before a state
        stop = stop_command(accepted['stop_action'], self._model_cache[1], self._last_q,
                            accepted['effort_limits'])
        self._commanding = False
        self._safe = stop.u.tolist()
        self._cmd_msg.data = self._safe
        if wait:
            acked = publish_acknowledged(self._cmd_pub, self._cmd_msg)
        else:
            self._cmd_pub.publish(self._cmd_msg)
            acked = None
        self.stops += 1
        what = ('zero torque' if stop.action == 'zero' or stop.q_held is None else
                f'the hold torque {self._safe} (G^ at q = {stop.q_held.tolist()})')
        self.get_logger().warn(f'{why}: published {what}'
                               + ('' if acked is not False else ' (not acknowledged in time)'))
        return True

    def destroy_node(self):
        # every way out of main() (a signal, the end of the spin, an exception in a callback)
        # passes here while the context is still valid: the stop command goes out first
        try:
            if self._configured:
                self._publish_stop('shutdown', wait=True)
        finally:
            super().destroy_node()
