"""smc_controller's motion start: when a motion starts and how new parameters come into use.

`MotionStart` is the part of nodes/smc_controller.py's node (a mixin, as
nodes/trajectory_input.py) that turns the parameters into a running law at a state: `_begin`
starts a new motion there (the law built from the parameters, a loop's commands in flight and
observer carried on, the section-3 designs logged), `_swap` takes pending parameters into use at
a state (a new motion for a new target, else the running law retuned), `_nominal` keeps the
nominal model while the parameters it is built from are unchanged. The law and its design are
the core's (core/params/tables.py `build_law`, core/control, core/design). Only the node's
executor thread calls in.
"""
from __future__ import annotations

from ..core.params.tables import build_law, controller_model

MODEL_KEYS = ('model', 'model_scale.inertia', 'model_scale.coriolis', 'model_scale.gravity',
              'model_scale.friction', 'friction.viscous', 'friction.coulomb')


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

    def _begin(self, ns: int, q, dq, values: dict, model) -> None:
        """A new motion at this state (t = 0 of the law)."""
        law = build_law(values, model=model, q_start=q, reference=self._reference)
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
        self._t0_ns = ns
        self._announce = True
        self._q_start = q
        self.motions += 1
        self.get_logger().info(f'motion start at stamp {ns * 1e-9:.6f} s: law {self._law_name}, '
                               f'q = {q.tolist()}, dq = {dq.tolist()}')
        if self._law_name.startswith('tvsl'):
            self._log_designs(law, designs)

    def _log_designs(self, law, designs) -> None:
        """Each joint's section-3 design of a TVSL motion start (and a torque-infeasible one)."""
        log = self.get_logger()
        for name, d in zip(self._joints, designs):
            peak = getattr(d, 'peak_torque', None)  # TorqueLineDesign (tvsl.torque_feasible)
            torque = '' if peak is None else (f', peak torque {peak:.6g} of limit '
                                              f'{d.effort_limit:g} N m')
            log.info(f'design {name}: e0 = {d.e0:.9g} rad, A = {d.A:.9g} 1/s^2, '
                     f't_f = {d.t_f:.9g} s, J = {d.itae:.9g} rad s^2, branch {d.branch}'
                     f'{torque}')
        if getattr(law, 'torque_infeasible', None):
            log.warn(f'tvsl.torque_feasible: no rotation rates keep this motion within '
                     f'effort_limits ({law.torque_infeasible}); the lines of section 3 are '
                     'used and the torque saturates')

    def _swap(self, ns: int, q, dq) -> bool:
        """Take the pending parameters into use at this state; False: do not answer it."""
        values, model, restart = self._pending
        if restart:
            # a new target (or a restarted plant): a set-point motion of the parameters,
            # replacing any trajectory (core/control/trajectory.py's times would not apply)
            self._drop_trajectory()
            try:
                self._begin(ns, q, dq, values, model)
            except ValueError as exc:
                # no new motion from this state: the running law's t0 and memory belong to a
                # motion that ended (a restarted plant's stamps may even lie before its t0), so
                # it must not answer; the restart stays pending for the next state
                self._drop('cannot start a motion here', f': {exc}')
                return False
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
