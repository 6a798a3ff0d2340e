r"""The discrete-time TVSL (`law: tvsl_discrete`) on paper 000's lines (3)-(4) (tvsl.py).

Laws (5)/(6) as printed only approach the paper's promises as T -> 0. This law keeps them at
the sample time T by steering the *next* sample towards the moving line.
With the torque held over [t_k, t_k + T] the joint acceleration a_k is nearly constant, so

    e(k+1)  = e_k + T de_k + T^2 a_k / 2 - (q_d(k+1) - q_d(k) - T dq_d(k))   (exact for a constant a)
    de(k+1) = de_k + T a_k - (dq_d(k+1) - dq_d(k))

Asking s(k+1) = de(k+1) + c(k+1) e(k+1) = rho s_k, with c(k+1) = c(t_k + T) of eq. (4) and
rho = exp(-steer_rate T) (0: deadbeat), gives per joint

    a_k = -[dq_k - dq_d(k+1) + c(k+1) (q_k + T dq_k - q_d(k+1)) - rho s_k] / (T + c(k+1) T^2 / 2)

and the torque u_k = D^ a_k + C^ dq_k + G^ + F^ + w^_k. On the line the sampled error obeys
de = -c e, which is eq. (7)/(9) sampled, so the ITAE and the peaks of eqs. (12), (8), (19) hold
to O(T). w^ is the lumped error -- the disturbance d(t) *and* the model error (D - D^) a +
(n - n^) -- estimated from the measured steps and predicted to the step the command is held over
(observer.py). u_{k-1} is the torque the plant really held (joint_states.effort when the caller
passes it as `applied`: a late or lost command is then not taken for a disturbance), else what
this law's own record of its commands says; a step over which nothing of this law was held (the
brakes before the first command took effect) is not used.

Command delay. With ``command_delay`` d the command of t_k is held over [t_k+d, t_k+d+1]. The law
then predicts the state at t_k + d T from the measured one on its nominal model with w^ and the
d commands in flight (delay.py) and answers that state: the lines start at t0 + d T (before that
the arm cannot follow them) and s, c are those of the predicted time.

Robustness. Deadbeat steering with the unfiltered one-step observer is exact on the nominal model
but its loop through the model error has a small stability region: D^/D < 1.14 with no delay
and none at all with a delay (stability.py derives the region; the figures match the closed
loop). steer_rate and the observer's bandwidth, window and horizon trade that region against the
speed at which s returns to the line and d(t) is rejected; left at 0 they are chosen for the
declared delay. The law has no switching term, so it does not chatter; `gamma`/`zeta` are not
used by it.

Inertia estimate (``inertia_estimate``, the node's default). The law estimates one factor
g = D / D^ online from its lumped error (inertia_estimate.py) and uses g D^ wherever it uses D^:
the torque, the observer's samples and the prediction; when g moves by more than 2 % in a
step the observer forgets its samples, which hold the old D^'s share of the error. The
model-error loop above then closes at D^'/D -> 1, so faster gains stay stable over D^/D in [0.5, 2]
(`AUTO_GAINS_ESTIMATE`). Measured on paper 000's example and the xArm7 (T = 2 ms, with d(t);
studies/delay.py, the README's tables, test_delay.py): every target of the envelope at d = 0,
1 and 2, D^/D in [0.5, 2] and the jittering delay included. Without it (the fixed-gain loop,
`AUTO_GAINS`, whose region stability.py derives): every target at d = 0; at d = 1 all but the
rise of |e| (up to 9e-4 rad against 1e-4); at d = 2 the ITAE (up to +5 %, +8.6 % at
D^/D = 0.5) and the rise; no divergence for D^/D in [0.5, 2] at any of them.
"""
from __future__ import annotations

import math

import numpy as np

from .delay import HoldLength, InFlight, Predictor, check_delay
from ..design.tvsl_lines import DesignError
from .inertia_estimate import InertiaScale
from .law import ControlOutput, control_output
from .observer import LumpedObserver
from .tvsl import TvslLaw
from ..dynamics.interface import ControllerModel

#: The discrete law's gains when its parameters are left to it, by the declared delay d:
#: (rho, beta, m, H) = (exp(-steer_rate T), 1 - exp(-observer_bandwidth T), the observer's
#: window [samples] and horizon [steps], observer.py). Chosen with the error model of
#: stability.py (each row's region covers D^/D in [0.5, 2] with spectral radius <= 0.97) and
#: on the nonlinear closed loop among the candidates it admits (README, "Command delay and
#: model error"): at d = 0 no filter and a 6-sample line; at d = 1 a 12-sample line and a slower
#: steering; from d = 2 a 112 rad/s filter -- a longer line there puts the acceleration at the
#: lines' corners above 1.3 a_max for D^/D = 2.
AUTO_GAINS = {0: (0.65, 1.0, 6, 1.0), 1: (0.9, 1.0, 12, 1.0)}
AUTO_GAINS_DELAYED = (0.8, 0.2, 2, 0.5)  # every d >= 2
#: ... and with the inertia estimate on (`inertia_estimate`, the node's default): the
#: model-error loop then closes at D^'/D -> 1 (inertia_estimate.py), so from d = 1 a faster
#: steering and filter, the line read 3.8 steps (d = 1) and d + 2.3 steps (d >= 2: one period
#: more per period of delay) ahead of its newest sample, near where the command acts once the
#: filter's lag of (1 - beta) / beta = 2.3 steps is counted. Chosen on the nonlinear loop
#: (studies/delay.py): every target of the envelope at d = 0, 1, 2 on paper 000's example and
#: the xArm7 (README tables "delay-targets" and "delay-targets-urdf").
AUTO_GAINS_ESTIMATE = {0: AUTO_GAINS[0], 1: (0.5, 0.3, 8, 3.8), 2: (0.5, 0.3, 8, 4.3)}
#: The observer forgets its samples when the inertia estimate g moves by more than this share
#: of itself in one step (they hold the old D^'s share of the error)
RESCALE_STEP = 0.02
#: A start at rest has begun once a moving joint's |de| reaches this fraction of one period of
#: its line's initial acceleration (a command that acted for a period gives ~1); see _late_start
STARTED = 0.1
MAX_LATE_START = 10  # periods the lines wait at most for a start at rest's first command


def auto_gains(delay: int, sample_time: float,
               inertia_estimate: bool = False) -> tuple[float, float, int, float]:
    """(steer_rate [1/s], observer_bandwidth [rad/s], window, horizon) of `AUTO_GAINS`, or
    of `AUTO_GAINS_ESTIMATE` for a law with the inertia estimate."""
    d = int(delay)
    if inertia_estimate:
        rho, beta, window, horizon = AUTO_GAINS_ESTIMATE[min(d, 2)]
        horizon += max(d - 2, 0)
    else:
        rho, beta, window, horizon = AUTO_GAINS.get(d, AUTO_GAINS_DELAYED)
    bandwidth = math.inf if beta == 1.0 else -math.log1p(-beta) / sample_time
    return -math.log(rho) / sample_time, bandwidth, window, horizon


class DiscreteTvslLaw(TvslLaw):
    """The discrete-time TVSL (module docstring) for an n-joint arm, on `TvslLaw`'s lines.

    Parameters
    ----------
    model, target, v_max, a_max, c_f, gamma, zeta, form, boundary, effort_limits, torque_feasible
        As `TvslLaw` (lines, limits, torque-feasible design); `gamma`, `zeta`, `form` and
        `boundary` are checked but not used: this law has no switching term.
    sample_time : float
        T [s], > 0.
    command_delay : int
        d [periods] the law compensates (core/control/delay.py).
    steer_rate, observer_bandwidth, observer_window, observer_horizon : optional
        The gains [1/s, rad/s, samples, periods]; None: `auto_gains` for d.
    inertia_estimate : bool
        The online estimate of D / D^ (module docstring). False here, the bare loop whose
        region core/design/stability.py derives; `params.build_law`, and so every node, CLI and
        study, takes the parameter table's default, true.
    """

    discrete = True

    def __init__(self, model: ControllerModel, target, *, v_max, a_max, c_f, gamma=0.0, zeta=0.0,
                 form: str = 'inertia', boundary=0.0, sample_time: float | None = None,
                 effort_limits=None, command_delay: int = 0, steer_rate: float | None = None,
                 observer_bandwidth: float | None = None, observer_window: int | None = None,
                 observer_horizon: float | None = None, torque_feasible: bool = False,
                 inertia_estimate: bool = False):
        super().__init__(model, target, v_max=v_max, a_max=a_max, c_f=c_f, gamma=gamma,
                         zeta=zeta, form=form, boundary=boundary, sample_time=sample_time,
                         effort_limits=effort_limits, torque_feasible=torque_feasible)
        n = self.n
        if not (sample_time and sample_time > 0.0 and math.isfinite(sample_time)):
            raise DesignError(f'sample_time = {sample_time!r} must be > 0 for the discrete TVSL')
        self.delay = check_delay(command_delay)
        auto = auto_gains(self.delay, self.T, inertia_estimate)
        steer_rate = auto[0] if steer_rate is None else steer_rate
        observer_bandwidth = auto[1] if observer_bandwidth is None else observer_bandwidth
        observer_window = auto[2] if observer_window is None else observer_window
        if not steer_rate > 0.0:
            raise DesignError(f'tvsl.steer_rate = {steer_rate!r} must be > 0 (inf: deadbeat)')
        if not observer_bandwidth > 0.0:
            raise DesignError(f'tvsl.observer_bandwidth = {observer_bandwidth!r} must be > 0 '
                              '(inf: no filter)')
        if observer_window != int(observer_window) or observer_window < 1:
            raise DesignError(f'tvsl.observer_window = {observer_window!r} must be a whole '
                              'number of samples >= 1')
        self.steer_rate = float(steer_rate)
        self.observer_bandwidth = float(observer_bandwidth)
        self.observer_window = int(observer_window)
        horizon = auto[3] if observer_horizon is None else float(observer_horizon)
        if not (math.isfinite(horizon) and horizon >= 0.0):
            raise DesignError(f'tvsl.observer_horizon = {observer_horizon!r} must be a finite '
                              'number of periods >= 0')
        self._observer_horizon = horizon
        # the per-joint arithmetic on Python floats, in numpy's order of operations (the same
        # bits as the array expressions in its comments): a numpy call costs ~0.3-0.5 us on a
        # 3- or 7-vector, one float operation ~0.03 us. Hence lists.
        self._qd_l = self.reference.position.tolist()  # a set-point: q_d and dq_d = 0 constant
        self._zero_l = [0.0] * n
        # s(k+1) = rho s(k) on the line's own sample: rho = exp(-steer_rate T), 0 = deadbeat
        self._rho = math.exp(-self.steer_rate * self.T)
        self.observer = LumpedObserver(self.T, self.observer_bandwidth,
                                       self.observer_window, self._observer_horizon)
        self.in_flight = InFlight(self.delay)
        # the model the law steers with and its observer measures against (delay.py)
        self._predictor = Predictor(model, self.data, self.T, substeps=0)
        self._holding = None  # what this law's record says is held over the current step
        # how many periods the plant holds each command (delay.py): the steering's horizon
        self.hold = HoldLength(self.T)
        self._waiting = None  # a start at rest waiting for its first command (_late_start)
        self.late_starts = 0  # periods its lines were moved back for one
        self._sent = None   # the last answer (a list) and how many answers ago one
        self._repeat = 0    # equalled its predecessor (an unchanged applied is no hold then)
        # D^' = g D^ with g estimated online (inertia_estimate.py); None: D^ as it is
        self.inertia = InertiaScale(self.T) if inertia_estimate else None
        self._last_state = None   # (q, dq) of the previous step, as lists: a standstill test

    # -- the lines' start and the step memory across motions --------------------------------
    def start(self, t0: float, q, dq):
        """TvslLaw.start; a start at rest then waits for its first command (`_late_start`)."""
        designs = super().start(t0, q, dq)
        moving = [i for i, d in enumerate(designs)
                  if d.branch != 'none' and math.isfinite(d.A) and d.A * abs(d.e0) > 0.0]
        self._waiting = None
        if self._shift is None and moving:
            # at rest a period after the first command should have acted: |de| < this
            # [answers since the first (0: it), moving joints, |de| below which one is at rest]
            self._waiting = [-1, moving, [STARTED * designs[i].A * abs(designs[i].e0) * self.T
                                         for i in moving]]
        return designs

    def _late_start(self, dq) -> None:
        """A start at rest whose first command has not taken effect when it should have (d + 1
        answers after it): the arm is still at rest, every moving joint slower than STARTED
        of one period of its line's initial acceleration A |e(0)|. The lines then start a
        period later (t0 += T), for at most MAX_LATE_START periods, instead of steering the
        arm after lines that left without it: a first command one period late (a loaded
        host, a stalled controller) otherwise costs one period of a_max caught up within a
        few, 1.05 a_max over the report's 20 ms window (test_motion_start.py). Needs no
        measured effort: the arm's own velocity tells it. An arm that static friction holds
        under a command that did act is read as late too: its lines then wait up to
        MAX_LATE_START periods for it, which asks nothing more of it."""
        w = self._waiting
        w[0] += 1
        if w[0] <= self.delay:
            return  # its first command cannot have acted on the state of this answer yet
        if w[0] > self.delay + MAX_LATE_START or \
                any(abs(dq[i]) >= lim for i, lim in zip(w[1], w[2])):
            self._waiting = None  # moving (or waited long enough): the motion has started
            return
        self.t0 += self.T
        self.late_starts += 1

    def _start_state(self, t0: float, q: np.ndarray, dq):
        """With ``command_delay`` d the first command takes effect at t0 + d T: the lines start
        there, from the state predicted for that time (the commands still in flight held)."""
        if self.delay:
            q, dq = self._predictor.predict(q, np.asarray(dq, dtype=float),
                                            self.in_flight.commands(), self.observer.estimate())
            t0 = t0 + self.delay * self.T
        return t0, q, dq

    def resume(self, old: TvslLaw) -> None:
        """Carry on `old`'s motion (same t0, same e(0), same step memory) with this law's gains."""
        if old.t0 is None:
            return
        delay, self.delay = self.delay, 0  # the lines as they are: no second prediction
        super().resume(old)
        self.delay = delay
        self._waiting = None  # (a retune: the motion's start is behind it, or waits on in old)
        if old.discrete:
            if old._waiting is not None:
                self._waiting = [old._waiting[0], old._waiting[1], old._waiting[2]]
            self.late_starts = old.late_starts
            self.observer.copy_from(old.observer)
            if old.delay == self.delay:
                self.in_flight, self._holding = old.in_flight, old._holding
            self.hold, self._sent, self._repeat = old.hold, old._sent, old._repeat
            self._carry_inertia(old)

    def continue_loop(self, old, shift: float) -> None:
        """A new motion of the same loop: keep `old`'s record of the commands in flight and its
        observer (the plant still holds what was sent); `shift` [s] is the new motion's clock
        origin on the old one's. Nothing is carried from a law that is not discrete."""
        if not getattr(old, 'discrete', False):
            return
        self.observer.copy_from(old.observer, shift)
        if old.delay == self.delay:
            self.in_flight, self._holding = old.in_flight, old._holding
            self.hold, self._sent, self._repeat = old.hold, old._sent, old._repeat
        self._carry_inertia(old)

    def _carry_inertia(self, old) -> None:
        """Carry `old`'s inertia estimate and make the observer's memory this law's: its last
        state's D^ is old's D^' = g_old D^_old, and this law measures against g_new D^_new.

        A retune of the model's inertia (D^_old / D^_new = ratio, taken from the traces at the
        motion's start) keeps g D^ where the estimate had put it once it has samples (g_new =
        g_old ratio: InertiaScale.copy_from); a law without the estimate (turned off), a fresh
        one (turned on: g = 1) or an estimate with no sample yet measures against another D^',
        and the observer then forgets the samples that held the old one's share of the error
        (LumpedObserver.rescale), as when g moves within a motion."""
        self._last_state = old._last_state
        g_old = old.inertia.g if getattr(old, 'inertia', None) is not None else 1.0
        ratio = 1.0
        q = self.q_start if self.t0 is not None else getattr(old, 'q_start', None)
        if old.model is not self.model and q is not None:
            before = float(np.trace(old.model.inertia(q, old.data)))
            after = float(np.trace(self.model.inertia(q, self.data)))
            # (a degenerate model, D^ = 0 by model_scale.inertia 0: no ratio, the estimate as is)
            if before > 0.0 and after > 0.0 and math.isfinite(before / after):
                ratio = before / after
            if abs(ratio - 1.0) < 1e-12:
                ratio = 1.0
        if self.inertia is not None and getattr(old, 'inertia', None) is not None:
            self.inertia.copy_from(old.inertia, ratio)
        g_new = self.inertia.g if self.inertia is not None else 1.0
        factor = g_new / (g_old * ratio)
        if abs(factor - 1.0) > 1e-12:
            self.observer.rescale(factor)

    def reset_observer(self) -> None:
        """Forget the step memory (last state, torque, lumped-error estimate).

        For a stream that was interrupted (no states for longer than the caller's timeout): what
        the plant held over the gap is not known (the last command, then zero or a driver's own
        fallback), so an estimate across it, or an extrapolation from before it, would feed a
        torque the plant never held back as a disturbance. The next step is then answered like
        the first of a motion (no lumped-error term), the observer starts again from it, and
        the motion (t0, e(0), lines) goes on.
        """
        self.observer.reset()
        self.in_flight.clear()
        self._holding = None
        self._last_state = None
        self.hold.reset()
        if self.inertia is not None:
            self.inertia.reset()

    # -- the law -----------------------------------------------------------------------------
    def step(self, t: float, q, dq, applied=None) -> ControlOutput:
        """Torque for the state (q, dq) sampled at t [s].

        `applied` is the torque the plant actually held over the step that ended at t
        (joint_states.effort); the observer uses it so that a late or lost command is not
        mistaken for a disturbance. None: what this law's own record of its commands says was
        held.
        """
        if self.t0 is None:
            self.start(t, q, dq)
        T = self.T
        q = q if type(q) is np.ndarray else np.asarray(q, dtype=float)
        if self._waiting is not None:
            self._late_start(dq)
        # the observer and the estimate keep dq until the next step: the law's own copy, so a
        # caller may reuse its buffer (~0.3 us)
        dq = np.array(dq, dtype=float)
        ql, dql = q.tolist(), dq.tolist()
        last, self._last_state = self._last_state, (ql, dql)
        D, n_hat = self._dynamics(q, dq)
        if applied is not None and self._holding is not None:
            held = np.asarray(applied, dtype=float)
            L = self.hold.update(t, held.tolist(), self._repeat > 0)
        else:  # nothing of ours held (braked, after a gap): the observer skips the step
            held = self._holding
            L = self.hold.update(t, None)
        still = last is not None and last[0] == ql and last[1] == dql
        if still and held is not None and not any(held.tolist()):
            # not a bit of motion under a torque reported as 0: the brakes held the arm (a first
            # answer that missed its period, arm_sim's command_timing), not the torque reported
            # -- as a sample it reads G^ as a disturbance and, in the inertia estimate, biased g
            # for good (paper 000, T = 10 ms: g = 0.55 on an exact model). Held still under a
            # torque (static friction) it is a sample: the observer's growing estimate of the
            # friction is what breaks the joint free.
            held = None
        g = 1.0
        if self.inertia is not None:
            g_old = self.inertia.g
            g = self.inertia.update(t, dq, D, n_hat, held)
            # (per step, not the drift since the last rescale: a g wandering under static
            # friction then forgot the observer's friction estimate again and again: 13x the
            # final error of paper 000 held by Coulomb friction it models exactly)
            if abs(g - g_old) > RESCALE_STEP * g_old:
                self.observer.rescale(g / g_old)
            D = D * g
        w = self.observer.update(t, dq, D, n_hat, held)
        if self.delay:
            commands = self.in_flight.commands()
            q, dq = self._predictor.predict(q, dq, commands, w, g)
            D, n_hat = self._dynamics(q, dq)
            if g != 1.0:
                D = D * g
        # the time the new command takes effect (float(): a numpy scalar t would make every
        # product below a slow numpy-scalar one, with the same bits)
        tau = float(t + self.delay * T - self.t0)
        q_d, dq_d, _ = self.reference(tau)  # a set-point: the same at tau + T
        cl = self._slope_lists(tau, rates=False)[0]
        c = self._c_final if cl is self._c_final_l else np.array(cl)
        rho = self._rho
        if L != 1.0:
            # held L periods (delay.HoldLength): steer onto the line over those L periods,
            # s(k+L) = rho^L s(k), so a command held as long as the last ones does not overshoot
            T, rho = L * T, rho ** L
        c1l = self._slope_lists(tau + T, rates=False)[0]
        if self.delay:  # the predicted state's
            ql, dql = q.tolist(), dq.tolist()
        # s = (dq - dq_d) + c (q - q_d);
        # a = -(dq - dq_d1 + c1 (q + T dq - q_d1) - rho s) / (T + 0.5 c1 T T), per joint
        s, a = [], []
        for qi, vi, qdi, vdi, ci, c1i in zip(ql, dql, self._qd_l, self._zero_l, cl, c1l):
            si = (vi - vdi) + ci * (qi - qdi)
            s.append(si)
            a.append(-(vi - vdi + c1i * (qi + T * vi - qdi) - rho * si)
                     / (T + 0.5 * c1i * T * T))
        s = np.array(s)
        u = D.dot(np.array(a)) + n_hat
        if w is not None:
            u = u + w
        u, sat = self.saturate(u)
        if not all(map(math.isfinite, u.tolist())):
            # (an overflow: a state far off the model's range) the caller sends something else
            # (smc_controller: the last safe command), so this answer is no record of what is
            # held; kept, it would feed the observer a NaN sample every step, and every later
            # answer would be NaN too. Forget the step memory, as after a gap: the next answer
            # is like a motion's first, and the observer starts again from it.
            self.reset_observer()
        else:
            ul = u.tolist()
            # equal answers in a row (saturated): for d + 2 answers, applied unchanged across
            # states may be two of them, not one held twice
            self._repeat = self.delay + 2 if ul == self._sent else max(self._repeat - 1, 0)
            self._sent = ul
            if self.delay:
                self._holding = commands[0]
                self.in_flight.sent(u)
            else:
                self._holding = u
        return control_output(u, s, c, self._dc_final, q_d, dq_d, sat)  # gain: zeros
