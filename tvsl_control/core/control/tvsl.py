r"""Time-varying switching lines (paper 000): lines (3)-(4) and laws (5) and (6) as printed.

Lines
-----
s_i = de_i + c_i(t) e_i with c_i(t) = A_i t for t < t_f,i = c_f,i / A_i and c_f,i after (eq. 4).
At t = 0 the arm rests (de = 0) and c = 0, so s(0) = 0: there is no reaching phase.

Laws as printed (`TvslLaw`), with the controller's estimates D^, C^, G^, F^:

    (5) u = C^ dq + G^ + F^ + D^ [ddq_d - c de - dc e] - C^ s - gamma sw(s)
    (6) u = C^ dq + G^ + F^ + D^ [ddq_d - c de - dc e] - D^ zeta sw(s)

sw(s) = sgn(s), or s / (|s| + delta) with a boundary layer (paper 001 eq. 47). F^ and ddq_d are
zero in paper 000 (no friction, set-point) and are kept so the law stays exact when they are not.
Under sampling with a zero-order hold these laws only approach the paper's promises as T -> 0;
the discrete-time law on the same lines, which keeps them at the sample time, is
tvsl_discrete.py (`law: tvsl_discrete`). A command delay of these laws is compensated by
delay.DelayCompensated around them.
"""
from __future__ import annotations

import math

import numpy as np

from ..design.tvsl_lines import DesignError, LineDesign, itae
from ..design.moving_start import design_through
from ..dynamics.model import joint_label
from .law import (ControlOutput, EffortLimit, control_output, model_dynamics, per_joint,
                  switching_function)
from .reference import SetPoint
from ..design.torque import TORQUE_BRANCH, TorqueLineDesign, torque_limited
from ..dynamics.interface import ControllerModel

FORMS = ('inertia', 'identity')


#: relative change of a joint's e(0) up to which a prepared start is taken (TvslLaw.prepare).
#: The start then keeps the prepared rate factor (core/design/torque.py's lambda) on its own
#: section-3 lines, so (13) and (18) hold exactly and only the peak torque differs from the
#: prepared one, by about this fraction (the torque along the path is smooth in e(0)). A held
#: arm drifts by ~1e-9 of its errors over a design's milliseconds; an arm still on the final
#: line of its previous motion (a trajectory's next point, the last one not reached) by
#: c_f |e_old| per second: 3.3e-4 of the new e(0) over a 13 ms design and 1.4e-3 over a 55 ms
#: one, measured on the xArm7 (a start further off searches again in the callback: 3-6 states
#: unanswered at 1 kHz)
PREPARED_RTOL = 1e-2


def _same_start(a, b) -> bool:
    """Rest lines `a` and `b` (one per joint) start from the same errors, within
    PREPARED_RTOL: the same joints held, the others' e(0) that close, the same limits."""
    for x, y in zip(a, b):
        if (x.branch == 'none') != (y.branch == 'none'):
            return False
        if (x.v_max, x.a_max, x.c_f) != (y.v_max, y.a_max, y.c_f):
            return False
        if x.branch != 'none' and not abs(x.e0 - y.e0) <= PREPARED_RTOL * abs(x.e0):
            return False
    return len(a) == len(b)


def _rescaled(prepared, lines) -> list:
    """The prepared torque-feasible design taken to the rest `lines` of a start a little off
    its own (`_same_start`): each moving joint's section-3 rate times the prepared factor, the
    peak torque fields those of the prepared design; the prepared design itself where the
    start is its own."""
    rest, designed = prepared[:2]
    if all(x.e0 == y.e0 for x, y in zip(rest, lines)):
        return designed
    out = []
    for new, old in zip(lines, designed):
        if new.branch == 'none' or not isinstance(old, TorqueLineDesign):
            out.append(new)  # held, or the section-3 lines of an infeasible design
            continue
        A = old.A / old.paper_A * new.A
        out.append(TorqueLineDesign(
            A=A, t_f=new.c_f / A, itae=itae(A, new.e0, new.c_f),
            branch=TORQUE_BRANCH if old.branch == TORQUE_BRANCH else new.branch,
            e0=new.e0, v_max=new.v_max, a_max=new.a_max, c_f=new.c_f,
            peak_torque=old.peak_torque, peak_time=old.peak_time,
            effort_limit=old.effort_limit, paper_A=new.A, paper_branch=new.branch))
    return out


class TvslLaw:
    """Paper 000's TVSL controller for an n-joint arm: laws (5)/(6) on the lines (3)-(4).

    Parameters
    ----------
    model : ControllerModel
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
    sample_time : float, optional
        T [s]: not used by the laws as printed (delay.DelayCompensated predicts with it);
        needed by the discrete law (tvsl_discrete.py).
    effort_limits : array_like, optional
        |u_i| limit [N m]; saturation is reported in the output.
    torque_feasible : bool
        With finite `effort_limits`: scale the rates down so that the designed motion's torque
        stays within them (core/design/torque.py). If no rate can (the static torque along
        the path breaks a limit), the lines of section 3 are kept and `torque_infeasible`
        says why.
    """

    #: the discrete-time law (tvsl_discrete.DiscreteTvslLaw), not the laws as printed
    discrete = False

    def __init__(self, model: ControllerModel, target, *, v_max, a_max, c_f, gamma=0.0, zeta=0.0,
                 form: str = 'inertia', boundary=0.0, sample_time: float | None = None,
                 effort_limits=None, torque_feasible: bool = False):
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
        self.T = sample_time
        self.saturate = EffortLimit(effort_limits, n)
        self.torque_feasible = bool(torque_feasible) and self.saturate.active
        self.torque_infeasible: str | None = None
        self._prepared = None  # (rest lines, their torque-feasible lines, infeasible): prepare()
        self.n = n
        self.t0 = None
        self.designs: tuple[LineDesign, ...] = ()
        # Per-step constants, fixed here: a retune builds a new law, it never mutates this one.
        self._sw = switching_function(self.boundary)
        self._dynamics = model_dynamics(model, self.data)

    # -- the lines -------------------------------------------------------------------------
    def start(self, t0: float, q, dq) -> tuple[LineDesign, ...]:
        """Begin a motion at (t0, q, dq): designs each line from e_i(0) = q_i - q_di (section 3).

        A moving start (dq != 0) joins the designed motion through this state (moving_start.py);
        the discrete law with a command delay starts the lines where its first command takes
        effect (`_start_state`)."""
        q = np.asarray(q, dtype=float)
        t0, q, dq = self._start_state(t0, q, dq)
        q_d, dq_d, _ = self.reference(0.0)
        de = np.zeros(self.n) if dq is None else np.asarray(dq, dtype=float) - dq_d
        designs, shift = [], np.zeros(self.n)
        for i, e0 in enumerate(q - q_d):
            d, shift[i] = self._line(i, e0, de[i])
            designs.append(d)
        self.torque_infeasible = None
        if self.torque_feasible and not np.any(shift):  # (a motion joined while moving keeps
            designs = self._torque_lines(designs, q_d, q)  # the section-3 rates: moving_start)
        self.designs = tuple(designs)
        # A = inf lines never rotate (t_f = 0); keep the product A t finite
        self._A = np.array([d.A if math.isfinite(d.A) else 0.0 for d in designs])
        # a line joined at t_s of its motion stops rotating t_f - t_s after the start
        self._shift = shift if np.any(shift) else None
        self._t_f = np.array([d.t_f for d in designs]) - shift
        # slope(): every line rotating before min t_f, every line final from max t_f on
        self._t_f_min = float(self._t_f.min()) if self.n else 0.0
        self._t_f_max = float(self._t_f.max()) if self.n else 0.0
        self._c_final = self.c_f.copy()
        self._c_final.setflags(write=False)
        self._dc_final = np.zeros(self.n)
        self._dc_final.setflags(write=False)
        # slope() per joint on floats (the same IEEE products as the arrays')
        self._lines_l = tuple(zip(self._A.tolist(), self._t_f.tolist(), self.c_f.tolist(),
                                  shift.tolist()))
        self._c_final_l, self._dc_final_l = self._c_final.tolist(), self._dc_final.tolist()
        self.t0 = float(t0)
        self.q_start = q.copy()
        return self.designs

    def _line(self, i: int, e0: float, de: float) -> tuple[LineDesign, float]:
        """Joint i's line and its join time t_s [s] for the error e0 [rad], de [rad/s]."""
        if abs(e0) < 1e-12:  # the trivial case of eq. (2): hold on the final line
            return LineDesign(math.inf, 0.0, 0.0, 'none', float(e0), self.v_max[i],
                              self.a_max[i], self.c_f[i]), 0.0
        try:
            # at rest: paper 000's line; moving: the designed motion through this state
            return design_through(e0, de, self.v_max[i], self.a_max[i], self.c_f[i])
        except DesignError as exc:
            raise DesignError(f'{joint_label(self.model, i)}: {exc}') from None

    def prepare(self, q, dq) -> None:
        """Design ahead what takes milliseconds in a start at (q, dq): the torque-feasible
        rates of a start at rest (core/design/torque.py, ~2-5 ms on a 7-joint arm; a moving
        start keeps the section-3 rates and has nothing to prepare). smc_controller calls it
        in a thread while the running motion still answers; the `start` that follows takes the
        result if its own e(0) is within PREPARED_RTOL of q's on every joint (the arm held
        still meanwhile, or nearly: `_rescaled`), and searches again otherwise. Only for a
        torque-feasible law.

        Raises
        ------
        DesignError
            As `start` (a joint's line cannot be designed).
        """
        if not self.torque_feasible:
            return
        q = np.asarray(q, dtype=float)
        q_d, dq_d, _ = self.reference(0.0)
        de = np.asarray(dq, dtype=float) - dq_d
        lines, shifts = zip(*(self._line(i, e0, de[i]) for i, e0 in enumerate(q - q_d)))
        if any(shifts):
            return
        self._prepared = (lines, self._torque_lines(lines, q_d, q), self.torque_infeasible)

    def _torque_lines(self, lines, q_d, q) -> list:
        """The torque-feasible version of the rest `lines` (sets `torque_infeasible`): the
        prepared one where it was designed for (nearly) the same start, else searched here."""
        prepared, self._prepared = self._prepared, None
        if prepared is not None and _same_start(prepared[0], lines):
            self.torque_infeasible = prepared[2]
            return _rescaled(prepared, lines)
        self.torque_infeasible = None
        try:
            return list(torque_limited(self.model, lines, q_d, self.saturate.limits, q).lines)
        except DesignError as exc:  # no rate meets the limits: the paper's lines, saturating
            self.torque_infeasible = str(exc)
            return list(lines)

    def _start_state(self, t0: float, q: np.ndarray, dq):
        """(t0, q, dq) the lines start from: the measured state here (the discrete law, with a
        command delay, predicts the one where its first command takes effect)."""
        return t0, q, dq

    def resume(self, old: 'TvslLaw') -> None:
        """Carry on `old`'s motion (same t0, same e(0)) with this law's gains."""
        if old.t0 is None:
            return
        self.start(old.t0, old.q_start, np.zeros(self.n))

    def continue_loop(self, old, shift: float) -> None:
        """A new motion of the same loop: the laws as printed carry nothing over (the discrete
        law keeps its observer and its commands in flight: tvsl_discrete.py)."""

    def reset_observer(self) -> None:
        """After a gap in the states: the laws as printed keep no step memory to forget."""

    def slope(self, tau: float):
        """(c(tau), dc/dt(tau)) of eq. (4) at time tau [s] since the motion start."""
        # after max t_f (most of a motion) the answer is a constant (read-only arrays)
        if tau >= self._t_f_max:
            return self._c_final, self._dc_final
        c, dc = self._slope_lists(tau)
        return np.array(c), np.array(dc)

    def _slope_lists(self, tau: float, rates: bool = True) -> tuple[list, list | None]:
        """`slope` per joint, as lists of floats (dc/dt None unless `rates`): the discrete law
        needs c per joint, and floats cost less than np.where pairs (2.5 -> 1.7 us on 7 joints)."""
        if tau >= self._t_f_max:
            return self._c_final_l, self._dc_final_l
        lines = self._lines_l
        if self._shift is not None:  # lines joined while moving: c_i = A_i (tau + t_s,i)
            c = [a * (tau + sh) if tau < tf else cf for a, tf, cf, sh in lines]
        elif tau < self._t_f_min:  # every line rotating
            c = [a * tau for a, _, _, _ in lines]
        else:
            c = [a * tau if tau < tf else cf for a, tf, cf, _ in lines]
        return c, [a if tau < tf else 0.0 for a, tf, _, _ in lines] if rates else None

    # -- laws (5) and (6) ------------------------------------------------------------------
    def step(self, t: float, q, dq, applied=None) -> ControlOutput:
        """Torque for the state (q, dq) sampled at t [s]; `applied` (the torque the plant held
        over the step that ended at t) is not used by the laws as printed."""
        if self.t0 is None:
            self.start(t, q, dq)
        tau = t - self.t0
        q_d, dq_d, ddq_d = self.reference(tau)
        e, de = q - q_d, dq - dq_d
        c, dc = self.slope(tau)
        s = de + c * e
        D, n_hat = self._dynamics(q, dq)
        # M.dot(x) rather than M @ x: the same BLAS product, half the call overhead
        if self.form == 'inertia':
            C = self.model.coriolis(q, dq, self.data)
            gain = self.gamma
            u = n_hat + D.dot(ddq_d - c * de - dc * e) - C.dot(s) - gain * self._sw(s)
        else:
            gain = self.zeta
            u = n_hat + D.dot(ddq_d - c * de - dc * e - gain * self._sw(s))
        u, sat = self.saturate(u)
        return control_output(u, s, c, gain, q_d, dq_d, sat)
