r"""Torque-feasible TVSL design: the torque limit as a third constraint beside (13) and (18).

Beyond paper 000. On its lines every joint moves in closed form (eqs. 7-10), so the whole
designed motion q(t) = q_d + e(t), dq = de(t), ddq = dde(t) is known before it starts, and so
is the torque it needs from the controller's nominal model (RNEA along it):

    tau(t) = D^(q) ddq + C^(q, dq) dq + G^(q) + F^(dq).

Rule for the coupled joints: one common factor lambda in (0, 1] on the rates of section 3,
A_i = lambda A_i^opt, the largest lambda for which max_t |tau_i(t)| <= effort_limit_i on
every joint (found by a bracketing false-position search; its A is the largest that meets
the limit). Why one factor and not one per joint:

* joint j's motion loads joint i through D_ij ddq_j and C, so joint i's limit does not fix
  A_i alone, and slowing only the joint that saturates may not help at all (a shoulder
  loaded by the elbow's acceleration);
* with one factor the motion is, in the rotation phase of eqs. (7)/(8), the same path
  q(sigma) traversed in the scaled time sigma = sqrt(lambda) t: de scales with sqrt(lambda),
  dde with lambda, so tau_i = G_i(q(sigma)) + lambda H_i(sigma) is affine in lambda at each
  point of a fixed path. max_sigma |tau_i| is then convex in lambda, and the feasible
  lambda form one interval [0, lambda*]: a bracket search finds its end, and the slowest
  limit lambda -> 0 is the static torque G + Coulomb along that path, checked first
  (DesignError when even that breaks a limit). After the last t_f the tail (9)/(10) starts
  at an error exp(-c_f^2 / 2 lambda A) e(0), exponentially small for small lambda.
* it keeps paper 000's design otherwise: lambda <= 1 only lowers each A, and the peak
  velocity (8)/(10) and acceleration A |e(0)| grow with A, so (13) and (18) still hold.
  Every moving joint's A then comes from the torque limit: branch ``torque``.

Grid (`_segments`): the torque is smooth between the corners t = 0 and each t_f,j (where
dde_j jumps by A_j e_j(t_f): the line stops), so the corners are sampled exactly, both
one-sided limits at each t_f (one ulp apart), and each smooth segment uniformly with a step
that is (a) at most 1/32 of the shortest time scale of the motion (1/sqrt(A_j): the peak
velocity time of eq. 8; 1/c_f,j: the tail's decay) and (b) small enough that no joint moves
more than 0.01 rad between samples (D, C, G vary with q on a scale of a radian: trigonometric
functions of the angles). A smooth peak between samples then exceeds the sampled one by at
most h^2 max|tau''| / 8, about 1e-4 of it for (a); every sampled local maximum within 1 % of
its joint's largest is refined by a bounded Brent search between its neighbours, which makes
the peak exact to ~1e-10 s in time. The grid ends when every error is below 1e-6 e(0) (then
tau is G(q_d) to that order); the hold at q_d, G^(q_d), is a sample too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .tvsl_lines import DesignError, LineDesign, design_line, error_on_line, itae, peak_velocity
from ..dynamics.interface import ControllerModel
from ..dynamics.model import joint_label

TORQUE_BRANCH = 'torque'
ANGLE_STEP = 0.01          # [rad] largest joint travel between samples (grid rule b)
STEPS_PER_TIME_SCALE = 32  # samples per shortest time scale of the motion (grid rule a)
MIN_SEGMENT_SAMPLES = 8
END_FRACTION = 1e-6        # the grid ends when every |e_i| < END_FRACTION |e_i(0)|
REFINE_WITHIN = 0.01       # refine sampled local maxima within 1 % of the joint's largest
SCALE_RTOL = 1e-10         # relative width of the final bracket on lambda
TINY_SPEED = 1e-300        # [rad/s] the direction of motion where dq = 0 (t = 0), see below


@dataclass(frozen=True)
class TorqueLineDesign(LineDesign):
    """One joint's line of a torque-feasible design (a `LineDesign` with the torque added).

    Attributes (beyond `LineDesign`'s A [1/s^2], t_f [s], itae = J of eq. 12 [rad s^2],
    branch, e0, v_max, a_max, c_f)
    ----------
    peak_torque : float
        max_t |tau_i(t)| of the designed motion with the nominal model [N m or N].
    peak_time : float
        A time at which it is reached [s] (``inf``: the hold at q_d).
    effort_limit : float
        |u_i| limit [N m or N]; ``inf``: none.
    paper_A : float
        A of section 3 alone (eqs. 14-23) [1/s^2].
    paper_branch : str
        Its branch.
    """

    peak_torque: float
    peak_time: float
    effort_limit: float
    paper_A: float
    paper_branch: str

    def as_dict(self) -> dict:
        return {**super().as_dict(), 'peak_torque': self.peak_torque,
                'peak_time': self.peak_time, 'effort_limit': self.effort_limit,
                'paper_A': self.paper_A, 'paper_branch': self.paper_branch}


@dataclass(frozen=True)
class MotionDesign:
    """The lines of one motion with the torque limit as a third constraint.

    Attributes
    ----------
    lines : tuple of TorqueLineDesign
    scale : float
        lambda: A_i = scale * paper_A_i (1: the torque limit does not bind).
    binding : int or None
        Index of the joint whose peak torque meets its limit (None: no limit binds).
    q0, q_d : ndarray
        Start and target [rad or m].
    """

    lines: tuple
    scale: float
    binding: int | None
    q0: np.ndarray
    q_d: np.ndarray

    @property
    def peak_torque(self) -> np.ndarray:
        return np.array([d.peak_torque for d in self.lines])


# ----------------------------------------------------------------------------------------------
# The designed motion and its torque
# ----------------------------------------------------------------------------------------------

def _held(d: LineDesign) -> bool:
    """A line with no motion (e(0) = 0, TvslLaw's 'none'): the joint holds its position."""
    return d.e0 == 0.0 or d.branch == 'none'


def designed_motion(t, lines, q_d):
    """q, dq, ddq of the designed motion at times t (eqs. 7-10), each of shape (N, n).

    At t_f the rotation stops and ddq jumps: ``error_on_line`` gives the right-hand value
    (pass ``np.nextafter(t_f, 0)`` for the left-hand one).
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    q_d = np.asarray(q_d, dtype=float)
    n = len(lines)
    q = np.empty((t.size, n))
    dq = np.zeros((t.size, n))
    ddq = np.zeros((t.size, n))
    rotating = []
    with np.errstate(over='ignore', invalid='ignore'):  # np.where evaluates the unused phase too
        for i, d in enumerate(lines):
            if _held(d):
                q[:, i] = q_d[i] + d.e0
            elif math.isfinite(d.A):
                rotating.append(i)
            else:
                e, de, dde = error_on_line(t, d.A, d.e0, d.c_f)
                q[:, i] = q_d[i] + e
                dq[:, i] = de
                ddq[:, i] = dde
        if rotating:
            # all these joints in one call (the same bits as one call each): the torque
            # design's refinement evaluates one instant at a time, where a per-joint call was
            # 3/4 of the time
            A, e0, c_f = (np.array([getattr(lines[i], k) for i in rotating])
                          for k in ('A', 'e0', 'c_f'))
            e, de, dde = error_on_line(t[:, None], A, e0, c_f)
            q[:, rotating] = q_d[rotating] + e
            dq[:, rotating] = de
            ddq[:, rotating] = dde
    return q, dq, ddq


class _Torque:
    """tau = D^ ddq + C^ dq + G^ + F^(dq) of a controller model, rows of states at once:
    its ``inverse_dynamics`` (RNEA, scaled as the model's estimate) plus ``friction_torque``."""

    def __init__(self, model: ControllerModel):
        self.model = model
        self.data = model.create_data()

    def __call__(self, q, dq, ddq, direction) -> np.ndarray:
        out = self.model.inverse_dynamics(q, dq, ddq, self.data)
        # At t = 0 the arm rests, and sgn(0) = 0 would drop the Coulomb friction that the motion
        # meets from t = 0+ on: evaluate F^ there just inside the direction of motion.
        dq_f = np.where(dq == 0.0, direction * TINY_SPEED, dq)
        return out + self.model.friction_torque(dq_f)


def designed_torque(model: ControllerModel, lines, q_d, t) -> np.ndarray:
    """Torque the designed motion needs at times t [s] with `model` (nominal), shape (N, n)."""
    q_d = np.asarray(q_d, dtype=float)
    q, dq, ddq = designed_motion(t, lines, q_d)
    return _Torque(model)(q, dq, ddq, _direction(lines))


def _direction(lines) -> np.ndarray:
    return np.array([0.0 if _held(d) else -math.copysign(1.0, d.e0) for d in lines])


# ----------------------------------------------------------------------------------------------
# Sampling grid and peaks
# ----------------------------------------------------------------------------------------------

def _segments(lines) -> list[np.ndarray]:
    """Sample times of the smooth pieces of the motion, corners included (module docstring)."""
    moving = [d for d in lines if not _held(d)]
    if not moving:
        return [np.zeros(1)]
    L = -math.log(END_FRACTION)
    ends, scales, corners = [], [], []
    for d in moving:
        if not math.isfinite(d.A):
            raise DesignError(f'A = inf (e(0) = {d.e0:g}, branch {d.branch}) starts the line at '
                              'c_f: a velocity step at t = 0 needs an unbounded torque; the '
                              'torque design needs a finite a_max')
        t_f = d.c_f / d.A
        ends.append(min(math.sqrt(2.0 * L / d.A), 0.5 * t_f + L / d.c_f))
        scales += [1.0 / math.sqrt(d.A), 1.0 / d.c_f]
        corners.append(t_f)
    t_end = max(ends)
    h = min(scales) / STEPS_PER_TIME_SCALE
    breaks = sorted({0.0, t_end, *(t for t in corners if t < t_end)})
    segs = []
    e_at = designed_motion(breaks, lines, np.zeros(len(lines)))[0]  # e at the breaks
    for k, (a, b) in enumerate(zip(breaks[:-1], breaks[1:])):
        # a bound on |de| over [a, b]: the peak of eqs. (8)/(10) while the line rotates, then
        # c_f |e(a)| (|e| falls on the fixed line)
        speed = max(peak_velocity(d.A, d.e0, d.c_f) if a < d.c_f / d.A else d.c_f * abs(e_at[k, i])
                    for i, d in enumerate(lines) if not _held(d))
        m = max(MIN_SEGMENT_SAMPLES, math.ceil((b - a) / h),
                math.ceil(speed * (b - a) / ANGLE_STEP))
        t = np.linspace(a, b, m + 1)
        if b in corners:
            t[-1] = np.nextafter(b, -math.inf)  # left-hand limit at t_f: ddq before the jump
        segs.append(t)
    return segs


def peak_torques(model: ControllerModel, lines, q_d, refine: bool = True):
    """(peak, time): max_t |tau_i(t)| of the designed motion and when, per joint.

    Parameters
    ----------
    model : ControllerModel
        The controller's nominal model.
    lines : sequence of LineDesign
        One per joint (a held joint, e0 = 0, keeps its position).
    q_d : array_like
        Target [rad or m].
    refine : bool
        Refine sampled local maxima (module docstring); False: the grid's maxima, a lower
        bound within about 1e-4 of the peaks.
    """
    q_d = np.asarray(q_d, dtype=float)
    torque = _Torque(model)
    direction = _direction(lines)
    segs = _segments(lines)
    taus = [np.abs(torque(*designed_motion(t, lines, q_d), direction)) for t in segs]
    hold = np.abs(torque(q_d[None, :] + [[d.e0 if _held(d) else 0.0 for d in lines]],
                         np.zeros((1, len(lines))), np.zeros((1, len(lines))),
                         np.zeros(len(lines)))[0])
    peak, when = hold.copy(), np.full(len(lines), math.inf)
    for t, tau in zip(segs, taus):
        k = np.argmax(tau, axis=0)
        better = tau[k, range(len(lines))] > peak
        peak = np.where(better, tau[k, range(len(lines))], peak)
        when = np.where(better, t[k], when)
    if not refine:
        return peak, when
    for t, tau in zip(segs, taus):
        for i in range(len(lines)):
            col = tau[:, i]
            inner = np.flatnonzero((col[1:-1] >= col[:-2]) & (col[1:-1] >= col[2:])
                                   & (col[1:-1] >= (1.0 - REFINE_WITHIN) * peak[i])) + 1
            for k in inner:
                def f(x, i=i):
                    return -abs(torque(*designed_motion(x, lines, q_d), direction)[0, i])
                lo, hi = min(t[k - 1], t[k + 1]), max(t[k - 1], t[k + 1])
                if not hi > lo:  # a corner sampled on both sides at one instant: no interval
                    continue
                from scipy.optimize import minimize_scalar  # lazily (start-up of the nodes)
                r = minimize_scalar(f, bounds=(lo, hi), method='bounded',
                                    options={'xatol': 1e-10 * max(1.0, t[k])})
                if -r.fun > peak[i]:
                    peak[i], when[i] = -r.fun, r.x
    return peak, when


def _static_peaks(model: ControllerModel, lines, q_d):
    """max |G^ + Coulomb| along the path of the lambda -> 0 limit (module docstring)."""
    moving = [d for d in lines if not _held(d)]
    L = -math.log(END_FRACTION)
    s_end = max(math.sqrt(2.0 * L / d.A) for d in moving)
    m = max(MIN_SEGMENT_SAMPLES, math.ceil(max(abs(d.e0) for d in moving) / ANGLE_STEP))
    s = np.linspace(0.0, s_end, m + 1)
    # the rotation-phase path of eq. (7); a held joint stays at q_d + e0 all along it
    q = np.array([q_d[i] + (np.full(s.shape, d.e0) if _held(d) else
                            d.e0 * np.exp(-d.A * s * s / 2.0))
                  for i, d in enumerate(lines)]).T
    z = np.zeros(q.shape)
    tau = np.abs(_Torque(model)(q, z, z, _direction(lines)))
    return tau.max(axis=0)


# ----------------------------------------------------------------------------------------------
# The design
# ----------------------------------------------------------------------------------------------

def scaled_lines(lines, lam: float) -> tuple:
    """`lines` with every moving joint's rate multiplied by lam (t_f and J of eq. 12 follow)."""
    out = []
    for d in lines:
        if _held(d) or lam == 1.0:
            out.append(d)
            continue
        A = lam * d.A
        out.append(LineDesign(A=A, t_f=d.c_f / A, itae=itae(A, d.e0, d.c_f), branch=d.branch,
                              e0=d.e0, v_max=d.v_max, a_max=d.a_max, c_f=d.c_f))
    return tuple(out)


def largest_scale(model: ControllerModel, lines, q_d, effort_limits, upper: float = 1.0,
                  peaks=None):
    """Largest lambda in (0, upper] whose designed motion (rates lambda A_i) stays within the
    limits, and the joint that binds there (None if `upper` itself is feasible).

    `peaks`: a dict that receives lambda -> (peak, time) of `peak_torques` for each lambda
    evaluated with refined peaks (the caller's final peaks need not be computed again: at a
    motion start of a 7-joint arm they were half of the design's time).

    Raises
    ------
    DesignError
        If the static torque along the path already breaks a limit (no lambda > 0 works).
    """
    q_d = np.asarray(q_d, dtype=float)
    lim = np.asarray(effort_limits, dtype=float)
    limited = np.isfinite(lim)

    def ratio(lam, refine):
        p, when = peak_torques(model, scaled_lines(lines, lam), q_d, refine=refine)
        if refine and peaks is not None:
            peaks[lam] = (p, when)
        r = np.where(limited, p / np.where(limited, lim, 1.0), 0.0)
        return float(r.max()) - 1.0, int(np.argmax(r))

    g_hi, i_hi = ratio(upper, True)
    if g_hi <= 0.0:
        return upper, None
    static = _static_peaks(model, lines, q_d)
    over = np.flatnonzero(limited & (static >= lim))
    if over.size:
        i = int(over[0])
        raise DesignError(f'{joint_label(model, i)}: the static torque along the path (gravity and '
                          f'Coulomb friction) reaches {static[i]:.6g} >= effort limit '
                          f'{lim[i]:g}: no rotation rate keeps this motion within the limit')
    g_lo = float(np.max(np.where(limited, static / np.where(limited, lim, 1.0), 0.0))) - 1.0
    lo, hi, i_bind, side = 0.0, upper, i_hi, 0
    while hi - lo > SCALE_RTOL * hi:
        # false position (Illinois): the bracket [feasible lo, infeasible hi] is kept
        x = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
        g, i = ratio(x, False)
        if -REFINE_WITHIN < g <= 1e-4:  # the grid's peaks are ~1e-4 low: decide on exact ones
            g, i = ratio(x, True)
        if g == 0.0:  # met exactly (a peak at t = 0 is affine in lambda: one step finds it)
            lo = hi = x
        elif g < 0.0:
            lo, g_lo = x, g
            if side == -1:
                g_hi *= 0.5
            side = -1
        else:
            hi, g_hi, i_bind = x, g, i
            if side == +1:
                g_lo *= 0.5
            side = +1
    return lo, i_bind


def torque_limited(model: ControllerModel, lines, q_d, effort_limits, q0=None) -> MotionDesign:
    """Torque-feasible version of paper 000's `lines` (one motion): the module's rule.

    Parameters
    ----------
    model : ControllerModel
        The controller's nominal model.
    lines : sequence of LineDesign
        Section 3's design per joint (`design_line`; held joints with e0 = 0 or branch 'none').
    q_d : array_like
        Target [rad or m].
    effort_limits : array_like or None
        |u_i| limits [N m or N]; inf or None: no torque constraint on that joint.
    q0 : array_like, optional
        Start (default q_d + e0); recorded only.
    """
    q_d = np.asarray(q_d, dtype=float)
    n = len(lines)
    lim = np.full(n, math.inf) if effort_limits is None else np.broadcast_to(
        np.asarray(effort_limits, dtype=float), (n,)).copy()
    if model.n != n or q_d.size != n:
        raise DesignError(f'{n} lines, {q_d.size} targets and a model of {model.n} joints')
    if np.any(~(lim > 0.0)):
        raise DesignError(f'effort_limits = {lim.tolist()} must be > 0 (inf: none)')
    moving = [d for d in lines if not _held(d)]
    lam, binding, known = 1.0, None, {}
    if moving and np.any(np.isfinite(lim)):
        lam, binding = largest_scale(model, lines, q_d, lim, peaks=known)
    scaled = scaled_lines(lines, lam)
    if any(not math.isfinite(d.A) for d in moving) and not np.any(np.isfinite(lim)):
        # a line at c_f from t = 0 (branch v2) steps the velocity: an impulse of torque
        peak, when = np.full(n, math.inf), np.zeros(n)
    elif lam in known:
        peak, when = known[lam]
    else:
        peak, when = peak_torques(model, scaled, q_d)
    out = []
    for i, (d, s) in enumerate(zip(lines, scaled)):
        branch = TORQUE_BRANCH if (binding is not None and not _held(d)) else d.branch
        out.append(TorqueLineDesign(A=s.A, t_f=s.t_f, itae=s.itae, branch=branch, e0=d.e0,
                                    v_max=d.v_max, a_max=d.a_max, c_f=d.c_f,
                                    peak_torque=float(peak[i]), peak_time=float(when[i]),
                                    effort_limit=float(lim[i]), paper_A=d.A,
                                    paper_branch=d.branch))
    q0 = q_d + np.array([d.e0 for d in lines]) if q0 is None else np.asarray(q0, dtype=float)
    return MotionDesign(lines=tuple(out), scale=lam, binding=binding, q0=q0, q_d=q_d)


def design_motion(model: ControllerModel, q0, q_d, v_max, a_max, c_f,
                  effort_limits=None) -> MotionDesign:
    """Paper 000's lines for e(0) = q0 - q_d (section 3), then the torque limit (`torque_limited`).

    Scalars broadcast to all joints; a joint with q0 = q_d is held. Limits in rad/s, rad/s^2,
    1/s, N m (inf: none; `effort_limits` None: the model's own, e.g. the URDF's).
    """
    q0 = np.asarray(q0, dtype=float)
    q_d = np.asarray(q_d, dtype=float)
    n = model.n
    if q0.size != n or q_d.size != n:
        raise DesignError(f'q0 has {q0.size} values and the target {q_d.size}; the model has '
                          f'{n} joints')
    v_max, a_max, c_f = (np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in
                         (v_max, a_max, c_f))
    lines = []
    for i, e0 in enumerate(q0 - q_d):
        if e0 == 0.0:
            lines.append(LineDesign(math.inf, 0.0, 0.0, 'none', 0.0, float(v_max[i]),
                                    float(a_max[i]), float(c_f[i])))
            continue
        try:
            lines.append(design_line(e0, v_max[i], a_max[i], c_f[i]))
        except DesignError as exc:
            raise DesignError(f'{joint_label(model, i)}: {exc}') from None
    lim = model.effort_limits if effort_limits is None else effort_limits
    return torque_limited(model, lines, q_d, lim, q0=q0)
