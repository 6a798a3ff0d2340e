r"""Time-varying switching lines (paper 000): lines (3)-(4), laws (5) and (6), and a discrete-time law.

Lines
-----
s_i = de_i + c_i(t) e_i with c_i(t) = A_i t for t < t_f,i = c_f,i / A_i and c_f,i after (eq. 4).
At t = 0 the arm rests (de = 0) and c = 0, so s(0) = 0: there is no reaching phase.

Laws as printed (`TvslLaw`, ``discrete=False``), with the controller's estimates D^, C^, G^, F^:

    (5) u = C^ dq + G^ + F^ + D^ [ddq_d - c de - dc e] - C^ s - gamma sw(s)
    (6) u = C^ dq + G^ + F^ + D^ [ddq_d - c de - dc e] - D^ zeta sw(s)

sw(s) = sgn(s), or s / (|s| + delta) with a boundary layer (paper 001 eq. 47). F^ and ddq_d are
zero in paper 000 (no friction, set-point) and are kept so the law stays exact when they are not.
Under sampling with a zero-order hold these laws only approach the paper's promises as T -> 0.

Discrete-time law (``discrete=True``, `law: tvsl_discrete`)
-------------------------------------------------------
Keeps the promises at the sample time T by steering the *next* sample onto the moving line.
With the torque held over [t_k, t_k + T] the joint acceleration a_k is nearly constant, so

    e(k+1)  = e_k + T de_k + T^2 a_k / 2 - (q_d(k+1) - q_d(k) - T dq_d(k))   (exact for a constant a)
    de(k+1) = de_k + T a_k - (dq_d(k+1) - dq_d(k))

Setting s(k+1) = de(k+1) + c(k+1) e(k+1) = 0, with c(k+1) = c(t_k + T) of eq. (4), gives per joint

    a_k = -[dq_k - dq_d(k+1) + c(k+1) (q_k + T dq_k - q_d(k+1))] / (T + c(k+1) T^2 / 2)

and the torque u_k = D^ a_k + C^ dq_k + G^ + F^ + d^_k. On the line the sampled error obeys
de = -c e, which is eq. (7)/(9) sampled, so the ITAE and the peaks of eqs. (12), (8), (19) hold
to O(T). The lumped error d^_k -- the disturbance d(t) *and* the model error (D - D^) a + (n - n^)
-- is estimated from the last step: the torque that was applied minus what the nominal model
says the measured mean acceleration needed,

    d^_k = u_{k-1} - C^ dq_{k-1} - G^ - F^ - D^(q_{k-1}) (dq_k - dq_{k-1}) / T.

This is a one-step-delay disturbance observer, predicted one step ahead by linear
extrapolation, d^_k = delta_k + (delta_k - delta_{k-1}): for d(t) = A cos(w t) the prediction
error is about A w^2 T^2 (1e-4 N m for paper 000's d_1 at T = 2 ms, against A w T = 6e-3 without
the extrapolation). u_{k-1} is the torque the plant really held (joint_states.effort when the
caller passes it as `applied`: a late or lost command is then not taken for a disturbance) and
the mean acceleration uses the real spacing of the two states.
For the constant factors of paper 001 (D^ = 0.95 D, C^ = 0.8 C, G^ = 0.9 G, F^ = 0.95 F) the
observer sees only the change of the model error over one step, which is why the law stays on
its line under those factors (test_tvsl.py). Its margin is on the inertia estimate: the step onto
the line multiplies the true acceleration by about D^/D, so an over-estimate over-corrects; on
paper 000's example the loop stays within its promises for D^/D in about [0.65, 1.14] and
diverges beyond (studies/robustness finds the same onset, 1.143). The law has no switching
term, so it does not chatter; `gamma`/`zeta` are not used by it.
"""
from __future__ import annotations

import math

import numpy as np

from .design import DesignError, LineDesign, design_line
from .law import (ControlOutput, EffortLimit, control_output, model_dynamics, per_joint,
                  switching_function)
from .reference import SetPoint
from .torque_design import torque_limited

FORMS = ('inertia', 'identity')

#: beta of the observer's prediction d^ = delta_k + beta (delta_k - delta_{k-1}) (module docstring)
OBSERVER_EXTRAPOLATION = 1.0  # eq. (5): V = s'Ds/2 ; eq. (6): V = s's/2


class TvslLaw:
    """Paper 000's TVSL controller for an n-joint arm.

    Parameters
    ----------
    model : NominalModel or ArmModel
        The controller's model (D^, C^, G^, F^).
    target : array_like or SetPoint
        q_d [rad or m].
    v_max, a_max : array_like
        Velocity [rad/s] and acceleration [rad/s^2] limits per joint (eqs. 13, 18).
    c_f : array_like
        Final slope of each line [1/s].
    gamma : array_like
        Switching gain of law (5) [N m]; paper 000 needs gamma_i >= d_i max.
    zeta : array_like
        Switching gain of law (6) [rad/s^2].
    form : {'inertia', 'identity'}
        Law (5) or law (6).
    boundary : array_like
        Boundary-layer width delta_i of eq. (47) [rad/s]; 0 = pure sign.
    discrete : bool
        Use the discrete-time law (module docstring) instead of the law as printed.
    sample_time : float
        T [s], needed by the discrete law.
    effort_limits : array_like, optional
        |u_i| limit [N m]; saturation is reported in the output.
    torque_feasible : bool
        With finite `effort_limits`: scale the rates down so that the designed motion's torque
        stays within them (core/torque_design.py). If no rate can (the static torque along
        the path breaks a limit), the lines of section 3 are kept and `torque_infeasible`
        says why.
    """

    def __init__(self, model, target, *, v_max, a_max, c_f, gamma=0.0, zeta=0.0,
                 form: str = 'inertia', boundary=0.0, discrete: bool = False,
                 sample_time: float | None = None, effort_limits=None,
                 torque_feasible: bool = False):
        n = model.n
        self.model = model
        self.data = model.create_data()
        self.reference = target if isinstance(target, SetPoint) else SetPoint(target)
        if self.reference.n != n:
            raise DesignError(f'target_positions has {self.reference.n} values, the model has '
                              f'{n} joints')
        self.v_max = per_joint(v_max, 'tvsl.v_max', n, positive=True)
        self.a_max = per_joint(a_max, 'tvsl.a_max', n, positive=True)
        self.c_f = per_joint(c_f, 'tvsl.c_f', n, positive=True)
        self.gamma = per_joint(gamma, 'tvsl.gamma', n, nonnegative=True)
        self.zeta = per_joint(zeta, 'tvsl.zeta', n, nonnegative=True)
        self.boundary = per_joint(boundary, 'tvsl.boundary', n, nonnegative=True)
        if form not in FORMS:
            raise DesignError(f'tvsl.form = {form!r} must be one of {FORMS}')
        self.form = form
        self.discrete = bool(discrete)
        if self.discrete and not (sample_time and sample_time > 0.0 and math.isfinite(sample_time)):
            raise DesignError(f'sample_time = {sample_time!r} must be > 0 for the discrete TVSL')
        self.T = sample_time
        self.saturate = EffortLimit(effort_limits, n)
        self.torque_feasible = bool(torque_feasible) and self.saturate.active
        self.torque_infeasible: str | None = None
        self.n = n
        self.t0 = None
        self.designs: tuple[LineDesign, ...] = ()
        # Per-step constants, fixed here: a retune builds a new law, it never mutates this one.
        self._sw = switching_function(self.boundary)
        self._dynamics = model_dynamics(model, self.data)

    # -- the lines -------------------------------------------------------------------------
    def start(self, t0: float, q, dq) -> tuple[LineDesign, ...]:
        """Begin a motion at (t0, q, dq): designs each line from e_i(0) = q_i - q_di (section 3)."""
        q = np.asarray(q, dtype=float)
        q_d, _, _ = self.reference(0.0)
        designs = []
        for i, e0 in enumerate(q - q_d):
            if abs(e0) < 1e-12:  # the trivial case of eq. (2): hold on the final line
                designs.append(LineDesign(math.inf, 0.0, 0.0, 'none', float(e0),
                                          self.v_max[i], self.a_max[i], self.c_f[i]))
                continue
            try:
                designs.append(design_line(e0, self.v_max[i], self.a_max[i], self.c_f[i]))
            except DesignError as exc:
                raise DesignError(f'joint {i + 1}: {exc}') from None
        self.torque_infeasible = None
        if self.torque_feasible:
            try:
                designs = torque_limited(self.model, designs, q_d, self.saturate.limits, q).lines
            except DesignError as exc:  # no rate meets the limits: the paper's lines, saturating
                self.torque_infeasible = str(exc)
        self.designs = tuple(designs)
        # A = inf lines never rotate (t_f = 0); keep the product A t finite for np.where
        self._A = np.array([d.A if math.isfinite(d.A) else 0.0 for d in designs])
        self._t_f = np.array([d.t_f for d in designs])
        # slope(): every line rotating before min t_f, every line final from max t_f on
        self._t_f_min = float(self._t_f.min()) if self.n else 0.0
        self._t_f_max = float(self._t_f.max()) if self.n else 0.0
        self._c_final = self.c_f.copy()
        self._c_final.setflags(write=False)
        self._dc_final = np.zeros(self.n)
        self._dc_final.setflags(write=False)
        self.t0 = float(t0)
        self.q_start = q.copy()
        self._prev = None  # (u, n^, D^, dq, tau) of the last discrete step
        self._lumped = None  # lumped-error estimate of the last step
        return self.designs

    def resume(self, old: 'TvslLaw') -> None:
        """Carry on `old`'s motion (same t0, same e(0), same step memory) with this law's gains."""
        if old.t0 is None:
            return
        self.start(old.t0, old.q_start, np.zeros(self.n))
        if self.discrete and old.discrete:
            self._prev, self._lumped = old._prev, old._lumped

    def reset_observer(self) -> None:
        """Forget the discrete law's step memory (last state, torque, lumped-error estimate).

        For a stream that was interrupted (no states for longer than the caller's timeout): what
        the plant held over the gap is not known (the last command, then zero or a driver's own
        fallback), so an estimate across it, or an extrapolation from before it, would feed a
        torque the plant never held back as a disturbance. The next step is then answered like
        the first of a motion (no lumped-error term), the observer starts again from it, and
        the motion (t0, e(0), lines) goes on. No effect on the laws as printed.
        """
        self._prev = None
        self._lumped = None

    def slope(self, tau: float):
        """(c(tau), dc/dt(tau)) of eq. (4) at time tau [s] since the motion start."""
        # the same values as the np.where pair below; its two calls cost ~2 us a step, and
        # after max t_f (most of a motion) the answer is a constant (read-only arrays)
        if tau >= self._t_f_max:
            return self._c_final, self._dc_final
        if tau < self._t_f_min:
            return self._A * tau, self._A.copy()
        rotating = tau < self._t_f
        c = np.where(rotating, self._A * tau, self.c_f)
        return c, np.where(rotating, self._A, 0.0)

    # -- the laws --------------------------------------------------------------------------
    def step(self, t: float, q, dq, applied=None) -> ControlOutput:
        """Torque for the state (q, dq) sampled at t [s].

        `applied` is the torque the plant actually held over the step that ended at t
        (joint_states.effort); the discrete law's observer uses it so that a late or lost
        command is not mistaken for a disturbance. None: the torque this law returned last.
        """
        if self.t0 is None:
            self.start(t, q, dq)
        tau = t - self.t0
        q_d, dq_d, ddq_d = self.reference(tau)
        e, de = q - q_d, dq - dq_d
        c, dc = self.slope(tau)
        s = de + c * e
        D, n_hat = self._dynamics(q, dq)
        # M.dot(x) rather than M @ x: the same BLAS product, half the call overhead
        if self.discrete:
            u, gain = self._discrete(tau, q, dq, D, n_hat, applied), np.zeros(self.n)
        elif self.form == 'inertia':
            C = self.model.coriolis(q, dq, self.data)
            gain = self.gamma
            u = n_hat + D.dot(ddq_d - c * de - dc * e) - C.dot(s) - gain * self._sw(s)
        else:
            gain = self.zeta
            u = n_hat + D.dot(ddq_d - c * de - dc * e - gain * self._sw(s))
        u, sat = self.saturate(u)
        if self.discrete:
            self._prev = (u, n_hat, D, dq, tau)
        return control_output(u, s, c, gain, q_d, dq_d, sat)

    def _discrete(self, tau, q, dq, D, n_hat, applied=None):
        T = self.T
        q_d1, dq_d1, _ = self.reference(tau + T)
        c1, _ = self.slope(tau + T)
        a = -(dq - dq_d1 + c1 * (q + T * dq - q_d1)) / (T + 0.5 * c1 * T * T)
        u = D.dot(a) + n_hat
        if self._prev is not None:
            u_prev, n_prev, D_prev, dq_prev, tau_prev = self._prev
            held = u_prev if applied is None else np.asarray(applied, dtype=float)
            dt = tau - tau_prev
            lumped = held - n_prev - D_prev.dot((dq - dq_prev) / dt)
            if self._lumped is None or abs(dt - T) > 0.5 * T:
                ahead = lumped  # no regular history (first step, or states were skipped)
            else:
                # extrapolate to the coming step: the lag error falls from O(T) to O(T^2)
                ahead = lumped + OBSERVER_EXTRAPOLATION * (lumped - self._lumped)
            self._lumped = lumped
            u = u + ahead
        return u
