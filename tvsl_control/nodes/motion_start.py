"""smc_controller's motion start: when a motion starts and how new parameters come into use.

`MotionStart` is the part of nodes/smc_controller.py's node (a mixin, as
nodes/trajectory_input.py) that turns the parameters into a running law at a state: `_begin`
starts a new motion there (the law built from the parameters, a loop's commands in flight and
observer carried on, the section-3 designs logged), `_swap` takes pending parameters into use at
a state (a new motion for a new target, else the running law retuned), `_nominal` keeps the
nominal model while the parameters it is built from are unchanged. The law and its design are
the core's (core/params/tables.py `build_law`, core/control, core/design). Only the node's
executor thread calls in, but for `MotionDesign`'s own thread.

A motion of a torque-feasible TVSL in real time (``use_sim_time`` false) is designed ahead
(`MotionDesign`, `_start`), whatever starts it: an activation, a new target, a trajectory's
next point. A thread builds the law and, at rest, searches its torque-feasible rates
(`TvslLaw.prepare`, 2-5 ms on a 7-joint arm) while the running motion answers every state (the
arm held on its line); the first state after it is ready starts the new motion, its clock from
that state, so the motion's first command is answered at once. With no running motion to
answer meanwhile (the first of an activation; after a state timeout or a plant restart, which
ended the running one) the states meanwhile are not answered, and the plant holds what it was
last sent (nothing, or the stop command). A law without the torque search starts in ~0.1-0.3 ms
and stays in the callback; in lockstep the plant waits for the answer, so the design runs in
the callback too. While a design runs Python switches threads every DESIGN_SWITCH_INTERVAL
instead of every 5 ms, and at SCHED_FIFO the design thread runs one priority below the loop:
preempted by the loop, never by the host's ordinary work while it holds the interpreter. The
interpreter lock is still shared: measured beside a 1 kHz loop, the loop woke up to ~1 ms late
during a design (5 ms late at the default interval), and ~1-4 ms now and then in the nodes,
when the design holding the lock is preempted by a FIFO thread of either node
(docs/architecture.md, "Still to do"). A start the arm drifted from during its design (still
on its previous motion's final line) keeps the prepared rates within TvslLaw's PREPARED_RTOL
instead of searching again here.
"""
from __future__ import annotations

import os
import queue
import sys
import threading

import numpy as np

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity

from ..core.params.tables import MODEL_KEYS, build_law, controller_model

#: [s] Python's thread switch interval while a motion is designed in its thread (5 ms otherwise)
DESIGN_SWITCH_INTERVAL = 50e-6


class MotionDesign:
    """A new motion's law, built (and at rest prepared: `TvslLaw.prepare`) by `Designer`.

    ``law`` is the built law once ``ready`` (None if building it failed: the take then builds
    it again in the callback, which reports the error); ``key`` is what it was started for (a
    parameter change, a trajectory's set-point, an activation's first motion: another key
    makes it stale)."""

    def __init__(self, ns: int, key, values: dict, model, q, dq, reference, near_target):
        self.ns = ns  # the stamp of the state it was started at
        self.key = key
        self.law = None
        self.ready = threading.Event()
        self._args = (values, model, q, dq, reference, near_target)

    def run(self) -> None:
        try:
            values, model, q, dq, reference, near_target = self._args
            law = build_law(values, model=model, q_start=q, reference=reference)
            prepare = getattr(getattr(law, 'law', law), 'prepare', None)
            if prepare is not None:
                prepare(near_target(law, 0.0, q), dq)
            self.law = law
        except Exception:  # noqa: BLE001 -- the thread must outlive any one design: the take
            pass           # then builds the law in the callback, which reports the error
        finally:
            self.ready.set()


class Designer:
    """The controller's design thread (named motion_design), started once: a thread per
    motion cost the loop ~0.4 ms to start. `submit` hands it a MotionDesign; Python's switch
    interval is DESIGN_SWITCH_INTERVAL from then until `done`."""

    def __init__(self):
        self._jobs = queue.SimpleQueue()
        self._switch = sys.getswitchinterval()
        self._busy = 0
        self._thread = threading.Thread(target=self._serve, name='motion_design', daemon=True)
        self._thread.start()

    def submit(self, job: MotionDesign) -> MotionDesign:
        if not self._busy:
            sys.setswitchinterval(min(self._switch, DESIGN_SWITCH_INTERVAL))
        self._busy += 1
        self._jobs.put(job)
        return job

    def done(self) -> None:
        """A submitted design was taken or dropped."""
        self._busy -= 1
        if not self._busy:
            sys.setswitchinterval(self._switch)

    def _serve(self) -> None:
        _name_thread(b'motion_design')
        _below_the_loop()
        while True:
            self._jobs.get().run()


def fast_log(logger, level: str, line: str) -> None:
    """`logger.info(line)` / `.warn(line)` without rclpy's caller lookup: rclpy's log call
    reads the caller's source line and resolves its path on every call (~0.2 ms, 0.4 ms
    with a design thread beside), so a 7-joint motion's nine lines made the answers to its
    next states late; this is ~8 us (rclpy's own C call, as its logger makes it)."""
    sev = LoggingSeverity.WARN if level == 'warn' else LoggingSeverity.INFO
    if logger.is_enabled_for(sev):
        _rclpy.rclpy_logging_rcutils_log(sev, logger.name, line, 'motion_start',
                                         __file__, 0)


def _name_thread(name: bytes) -> None:
    """The calling thread's name as ps and /proc show it (PR_SET_NAME), where prctl exists."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(15, ctypes.c_char_p(name[:15]), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _below_the_loop() -> None:
    """At SCHED_FIFO p (the node's thread_priority, inherited from the loop thread): this
    thread at p - 1, so that the loop preempts it; at the ordinary scheduler: unchanged."""
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            p = os.sched_getparam(0).sched_priority
            if p > 1:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p - 1))
    except (OSError, AttributeError):
        pass


def needs_torque_solver(law) -> bool:
    """True for a TVSL law that scales its rates to effort limits (core/design/torque.py: its
    peak search refines with scipy.optimize, ~0.6 s to import). Loaded at configure for such a
    law; one that gains effort limits live loads it in that parameter change's trial start."""
    return bool(getattr(getattr(law, 'law', law), 'torque_feasible', False))


def model_key(values: dict) -> tuple:
    """What the nominal model is built from: equal keys, the same model (kept across changes)."""
    return tuple(tuple(v) if isinstance(v, list) else v for v in (values[k] for k in MODEL_KEYS))


class MotionStart:
    """smc_controller's motion start (a mixin of its node; module docstring).

    Uses the node's ``_law``, ``_law_name``, ``_joints``, ``_t0_ns``, ``_last_ns``,
    ``_after_timeout``, ``_q_start``, ``_pending``, ``_values``, ``_model_cache``,
    ``_reference``, ``_near_target``, ``_drop``, ``_drop_trajectory`` and the logger; sets
    ``_law``, ``_t0_ns``, ``_announce`` (the motion start is to be published), ``_q_start``,
    ``motions``, ``_pending`` and ``_values``.
    """

    def _nominal(self, values: dict):
        """The nominal model of `values`: the one in use while its parameters are unchanged."""
        key, model = self._model_cache
        if key is not None and key == model_key(values):
            return model
        return controller_model(values)

    def _start(self, key, ns: int, q, dq, values: dict, model, reference) -> bool:
        """A new motion at this state (`_begin`), or False while it is designed ahead.

        In real time a torque-feasible TVSL motion is designed in the design thread first
        (module docstring): the first call submits it, and the first state after it is ready
        starts the motion (True), its clock from there. Meanwhile the caller answers with the
        running motion, or not at all (an activation's first motion, or one after a state
        timeout: the plant holds what it was last sent). `key` names what the motion is for;
        another key than the design's makes that one stale. Raises ValueError (from
        `_begin`) if no motion can start here."""
        law = ahead = None
        if self._real_time and needs_torque_solver(self._law):
            job = self._design
            if job is None or job.key is not key:
                self._drop_design()
                job = self._design = self._designer.submit(MotionDesign(
                    ns, key, values, model, q, dq, reference, self._near_target))
            if not job.ready.is_set():
                return False
            law, ahead = job.law, (job.ns, self._running(ns))
            self.designed_ahead += law is not None
            self._drop_design()
        self._begin(ns, q, dq, values, model, reference, law, ahead)
        return True

    def _begin(self, ns: int, q, dq, values: dict, model, reference, law=None,
               ahead=None) -> None:
        """A new motion at this state (t = 0 of the law) towards `reference` (None: the
        parameters' target_positions); `law`: built already (MotionDesign) from the state at
        stamp ``ahead[0]`` [ns] on, ``ahead[1]``: the running motion answered meanwhile."""
        if law is None:
            law = build_law(values, model=model, q_start=q, reference=reference)
        q = self._near_target(law, 0.0, q)
        old, carry = self._law, getattr(law, 'continue_loop', None)
        if carry is not None and old is not None and self._t0_ns is not None \
                and not self._after_timeout and ns > self._last_ns:
            # a new motion of the same loop: the commands in flight and the observer's samples
            # are still the plant's (core/control/delay.py, core/control/observer.py); its
            # clock starts here
            carry(old, (ns - self._t0_ns) * 1e-9)
        designs = law.start(0.0, q, dq)
        self._law = law
        self._reference = reference
        self._t0_ns = ns
        self._announce = True
        self._q_start = q
        self.motions += 1
        self._motion_log = self._motion_lines(ns, q, dq, law, designs, ahead)

    def _motion_lines(self, ns: int, q, dq, law, designs, ahead=None) -> list:
        """(level, line) of the motion start and each joint's section-3 design of a TVSL one
        (and a torque-infeasible one's warning), logged once the motion's first command is
        out (`fast_log`)."""
        out = [('info', f'motion start at stamp {ns * 1e-9:.6f} s: law {self._law_name}, '
                        f'q = {q.tolist()}, dq = {dq.tolist()}')]
        if ahead is not None:
            since, answered = ahead
            meanwhile = ('the running motion answered meanwhile' if answered else
                         'not answered meanwhile: the plant held the last command it had')
            out.append(('info', f'designed ahead from the state at stamp {since * 1e-9:.6f} s '
                                f'({(ns - since) * 1e-6:.0f} ms before; {meanwhile})'))
        if not self._law_name.startswith('tvsl'):
            return out
        for name, d in zip(self._joints, designs):
            peak = getattr(d, 'peak_torque', None)  # TorqueLineDesign (tvsl.torque_feasible)
            torque = '' if peak is None else (f', peak torque {peak:.6g} of limit '
                                              f'{d.effort_limit:g} N m')
            out.append(('info', f'design {name}: e0 = {d.e0:.9g} rad, A = {d.A:.9g} 1/s^2, '
                                f't_f = {d.t_f:.9g} s, J = {d.itae:.9g} rad s^2, branch '
                                f'{d.branch}{torque}'))
        if getattr(law, 'torque_infeasible', None):
            out.append(('warn', f'tvsl.torque_feasible: no rotation rates keep this motion '
                                f'within effort_limits ({law.torque_infeasible}); the lines of '
                                'section 3 are used and the torque saturates'))
        return out

    def _log_motion(self) -> None:
        """Log the motion's lines (`_motion_lines`), after its first answer is out."""
        lines, self._motion_log = self._motion_log, []
        for level, line in lines:
            fast_log(self.get_logger(), level, line)

    def _swap(self, ns: int, q, dq) -> bool:
        """Take the pending parameters into use at this state; False: do not answer it."""
        values, model, restart = self._pending
        if restart:
            # a new target (or a restarted plant): a set-point motion of the parameters,
            # replacing any trajectory (core/control/trajectory.py's times would not apply)
            self._drop_trajectory()
            try:
                started = self._start(self._pending, ns, q, dq, values, model, None)
            except ValueError as exc:
                # no new motion from this state: the running law's t0 and memory belong to a
                # motion that ended (a restarted plant's stamps may even lie before its t0), so
                # it must not answer; the restart stays pending for the next state
                self._drop('cannot start a motion here', f': {exc}')
                return False
            if not started:  # designed ahead: the running motion answers meanwhile, if any
                return self._running(ns)
            self._pending = None
            self._values = values
            return True
        self._pending = None
        self._values = values
        try:
            law = build_law(values, model=model, q_start=self._q_start,
                            reference=self._reference)
            law.resume(self._law)
        except ValueError as exc:  # validated already; keep the running law if it still fails
            self.get_logger().error(f'could not take the new parameters into use: {exc}')
            return True
        self._law = law
        self.get_logger().info(f'retuned law in use from the state at stamp {ns * 1e-9:.6f} s')
        return True

    def _running(self, ns: int) -> bool:
        """A running motion can answer this state (not the first one of an activation, and
        not after a state timeout or a plant restart: that motion ended)."""
        return (self._law is not None and self._t0_ns is not None and not self._after_timeout
                and ns > self._last_ns)

    def _drop_design(self) -> None:
        """Forget a design in its thread (taken, stale, or the node stops answering)."""
        if self._design is not None:
            self._designer.done()
            self._design = None
