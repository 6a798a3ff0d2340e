r"""A time-invariant switching line under paper 000's limits: the rival of the TVSL.

Paper 000 says its rotating line removes the reaching phase and so does better than a
conventional time-invariant line. This module defines that rival so the claim can be measured.

The line
--------
s_i = de_i + c_f,i e_i, with the TVSL's *final* slope c_f (the two lines coincide once the TVSL
stops rotating). From paper 000's start (e(0) = e0 != 0, de(0) = 0), s(0) = c_f e0 != 0: the
state has to reach the line first. To respect the same |de| <= v_max (13) and |dde| <= a_max
(18) the reaching must be limited; two reaching laws, both defined on the error dynamics
dde = a (what a computed-torque law commands):

``constant_rate`` -- the conventional reaching law ds/dt = -k sgn(s), i.e. a = -c_f de - k sgn(s)
    until s = 0, then the line (a = -c_f de). From rest, with sigma = sgn(e0) and E = |e0|,

        de(t) = -sigma (k / c_f) (1 - exp(-c_f t)),
        e(t)  = e0 - sigma (k / c_f) (t - (1 - exp(-c_f t)) / c_f),     s(t) = c_f e0 - sigma k t,

    the line is reached at t_r = c_f E / k with no overshoot, and after t_r
    e = e(t_r) exp(-c_f (t - t_r)). |dde| is largest at t = 0 (= k); |de| grows during the reaching
    and is largest at t_r, (k / c_f)(1 - exp(-c_f^2 E / k)); on the line both fall (and
    c_f |de(t_r)| < k, so entering the line needs less than k). k plays the part of the TVSL's A:
    the ITAE falls as k grows (`itae` is decreasing in k; the tests check it), so the fair choice
    is the largest k that meets both limits: k = min(a_max, k_v), with k_v the root of
    (k / c_f)(1 - exp(-c_f^2 E / k)) = v_max (none, i.e. k_v = inf, when c_f E <= v_max).

``saturated`` -- as fast as the limits allow: a = -sigma a_max until |de| = v_max, cruise at
    v_max, and slide on the line from where it is met (a bang-bang/cruise approach, the
    time-optimal way onto the line). Closed form in two cases: the velocity limit is met first
    (accelerate to v_max by t_1 = v_max / a_max, cruise until c_f |e| = v_max at t_r), or the
    line is met during the acceleration, at t_r = (sqrt(a^2 + 2 c_f^2 a E) - a) / (c_f a). Either
    way entering the line needs dde = c_f |de(t_r)|, which must not exceed a_max; if it would,
    the sampled law leaves the line briefly and `design_fixed_line` reports ``closed_form=False``.

Both use the final slope and the limits of the TVSL they are compared with; neither has a
parameter left to tune. The sampled law `FixedLineLaw` is built like ``tvsl_discrete``
(`tvsl_discrete.py`): it commands the joint acceleration that puts the *next* sample where the
reaching law says (s(k+1) = sgn(s_k) max(|s_k| - k T, 0) for ``constant_rate``; s(k+1) = 0
clipped to |a| <= a_max and |de(k+1)| <= v_max for ``saturated``), and adds the same
lumped-error observer (observer.py, with the discrete TVSL's gains at no delay), so the two laws
differ only in their line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design.errors import DesignError
from ..design.tvsl_lines import bisect_root
from .law import ControlOutput, EffortLimit, per_joint
from ..dynamics.model import joint_label
from .observer import LumpedObserver
from .reference import SetPoint
from .tvsl_discrete import auto_gains
from ..dynamics.interface import ControllerModel

REACHING_LAWS = ('constant_rate', 'saturated')


@dataclass(frozen=True)
class FixedLineDesign:
    """The motion of one joint on a fixed line s = de + c_f e from rest (module docstring).

    Attributes
    ----------
    reaching : str
        'constant_rate' or 'saturated'.
    k : float
        Reaching rate of ds/dt = -k sgn(s) [rad/s^2] (nan for 'saturated').
    binding : str
        Limit that set k ('a', 'v'), 'given' when k was chosen by the caller; for 'saturated':
        'v' if v_max is met before the line, 'line' if the line is met first.
    t_r : float
        Reaching time: the state is on the line from t_r on [s].
    e_r : float
        |e(t_r)| [rad].
    itae : float
        int_0^inf t |e| dt of the ideal motion [rad s^2] (nan when ``closed_form`` is False).
    peak_velocity, peak_acceleration : float
        max |de| [rad/s] and max |dde| [rad/s^2] of the ideal motion.
    closed_form : bool
        False when entering the line would need more than a_max (saturated only).
    t_1 : float
        'saturated' with binding 'v': end of the acceleration phase [s]; else t_r.
    e0, v_max, a_max, c_f : float
        Inputs [rad, rad/s, rad/s^2, 1/s].
    """

    reaching: str
    k: float
    binding: str
    t_r: float
    e_r: float
    itae: float
    peak_velocity: float
    peak_acceleration: float
    closed_form: bool
    t_1: float
    e0: float
    v_max: float
    a_max: float
    c_f: float

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _check(e0, v_max, a_max, c_f):
    if not math.isfinite(e0) or e0 == 0.0:
        raise DesignError(f'e_i(0) = {e0!r}: a fixed-line motion needs a finite, nonzero error')
    if not (c_f > 0.0 and math.isfinite(c_f)):
        raise DesignError(f'c_f = {c_f!r}: the line slope must be positive and finite (1/s)')
    if not v_max > 0.0:
        raise DesignError(f'v_max = {v_max!r}: the velocity limit must be positive (rad/s)')
    if not (a_max > 0.0 and math.isfinite(a_max)):
        raise DesignError(f'a_max = {a_max!r}: the fixed line needs a finite, positive '
                          'acceleration limit (it sets the reaching rate)')


def _reaching_velocity(k, E, c):
    """|de(t_r)| of the constant-rate reaching, (k/c)(1 - exp(-c^2 E / k)); increasing in k."""
    return k / c * -math.expm1(-c * c * E / k)


def reaching_rate(e0: float, v_max: float, a_max: float, c_f: float) -> tuple[float, str]:
    """Largest k of ds/dt = -k sgn(s) meeting |dde| <= a_max and |de| <= v_max; (k, binding)."""
    E = abs(e0)
    if math.isinf(v_max) or c_f * E <= v_max:
        return a_max, 'a'  # |de| < c_f E <= v_max for every k
    if _reaching_velocity(a_max, E, c_f) <= v_max:
        return a_max, 'a'
    k_v = bisect_root(lambda k: _reaching_velocity(k, E, c_f) - v_max, 1e-12 * a_max, a_max)
    return k_v, 'v'


def _itae_constant_rate(E, c, k, t_r, e_r):
    i1 = -math.expm1(-c * t_r) / c**2 - t_r * math.exp(-c * t_r) / c  # int_0^tr t e^{-ct} dt
    reach = E * t_r**2 / 2.0 - (k / c) * (t_r**3 / 3.0 - (t_r**2 / 2.0 - i1) / c)
    return reach + e_r * (t_r / c + 1.0 / c**2)


def design_fixed_line(e0: float, v_max: float, a_max: float, c_f: float,
                      reaching: str = 'constant_rate', k: float | None = None) -> FixedLineDesign:
    """The ideal motion on the fixed line of slope c_f under the limits (module docstring).

    Parameters
    ----------
    e0 : float
        Initial error [rad], nonzero; de(0) = 0.
    v_max, a_max : float
        Limits of eqs. (13), (18) [rad/s, rad/s^2]; a_max finite.
    c_f : float
        Slope of the line [1/s] (the TVSL's final slope).
    reaching : {'constant_rate', 'saturated'}
    k : float, optional
        constant_rate only: use this reaching rate instead of the largest admissible one
        (for J(k) curves); the limits are then not enforced.

    Raises
    ------
    DesignError
        Bad inputs or an unknown reaching law.
    """
    e0, v_max, a_max, c_f = float(e0), float(v_max), float(a_max), float(c_f)
    _check(e0, v_max, a_max, c_f)
    if reaching not in REACHING_LAWS:
        raise DesignError(f'reaching = {reaching!r} must be one of {REACHING_LAWS}')
    E, c = abs(e0), c_f
    common = dict(reaching=reaching, e0=e0, v_max=v_max, a_max=a_max, c_f=c_f)
    if reaching == 'constant_rate':
        if k is None:
            k, binding = reaching_rate(e0, v_max, a_max, c_f)
        else:
            k, binding = float(k), 'given'
            if not (k > 0.0 and math.isfinite(k)):
                raise DesignError(f'k = {k!r}: the reaching rate must be positive and finite')
        t_r = c * E / k
        v_r = _reaching_velocity(k, E, c)
        e_r = v_r / c  # on the line: |de| = c |e|
        return FixedLineDesign(k=k, binding=binding, t_r=t_r, e_r=e_r,
                               itae=_itae_constant_rate(E, c, k, t_r, e_r), peak_velocity=v_r,
                               peak_acceleration=k, closed_form=True, t_1=t_r, **common)
    a, v = a_max, v_max
    t_hit = (math.sqrt(a * a + 2.0 * c * c * a * E) - a) / (c * a)  # line met while accelerating
    if math.isinf(v) or a * t_hit <= v:
        t_r = t_1 = t_hit
        v_r = a * t_hit
        e_r = E - a * t_hit**2 / 2.0
        reach = E * t_r**2 / 2.0 - a * t_r**4 / 8.0
        binding = 'line'
    else:
        t_1 = v / a
        e_1 = E - v * v / (2.0 * a)
        t_r = t_1 + (e_1 - v / c) / v
        v_r, e_r = v, v / c
        reach = (E * t_1**2 / 2.0 - a * t_1**4 / 8.0
                 + (e_1 + v * t_1) * (t_r**2 - t_1**2) / 2.0 - v * (t_r**3 - t_1**3) / 3.0)
        binding = 'v'
    ok = c * v_r <= a * (1.0 + 1e-12)
    itae_ = reach + e_r * (t_r / c + 1.0 / c**2) if ok else math.nan
    return FixedLineDesign(k=math.nan, binding=binding, t_r=t_r, e_r=e_r, itae=itae_,
                           peak_velocity=v_r, peak_acceleration=a, closed_form=ok, t_1=t_1,
                           **common)


def error_on_fixed_line(t, d: FixedLineDesign):
    """e(t), de(t), dde(t) of the ideal motion `d` [rad, rad/s, rad/s^2]."""
    t = np.asarray(t, dtype=float)
    sg, E, c = math.copysign(1.0, d.e0), abs(d.e0), d.c_f
    after = t >= d.t_r
    tail = d.e_r * np.exp(-c * np.clip(t - d.t_r, 0.0, None))
    if d.reaching == 'constant_rate':
        k = d.k
        x = np.minimum(t, d.t_r)
        ex = np.exp(-c * x)
        e_reach = E - (k / c) * (x - (1.0 - ex) / c)
        de_reach = -(k / c) * (1.0 - ex)
        dde_reach = -k * ex
    else:
        a, v = d.a_max, d.v_max
        x = np.minimum(t, d.t_1)
        e_reach = np.where(t < d.t_1, E - a * x**2 / 2.0,
                           E - a * d.t_1**2 / 2.0 - v * (np.minimum(t, d.t_r) - d.t_1))
        de_reach = np.where(t < d.t_1, -a * x, -v)
        dde_reach = np.where(t < d.t_1, -a, 0.0)
    e = np.where(after, tail, e_reach)
    de = np.where(after, -c * tail, de_reach)
    dde = np.where(after, c * c * tail, dde_reach)
    return sg * e, sg * de, sg * dde


def itae(d: FixedLineDesign, horizon: float = math.inf) -> float:
    """int_0^H t |e(t)| dt of the ideal motion [rad s^2]; the closed form for H = inf."""
    if math.isinf(horizon):
        return d.itae
    E_t = lambda x: x * abs(float(error_on_fixed_line(x, d)[0]))
    H = float(horizon)
    cut = sorted({0.0, min(d.t_1, H), min(d.t_r, H)})
    from scipy.integrate import quad
    total = sum(quad(E_t, lo, hi, limit=200, epsabs=1e-13, epsrel=1e-12)[0]
                for lo, hi in zip(cut, cut[1:]) if hi > lo)
    if H > d.t_r:  # tail e_r exp(-c (t - t_r)) from t_r to H, in closed form
        c, tr = d.c_f, d.t_r
        prim = lambda x: -d.e_r * math.exp(-c * (x - tr)) * (x / c + 1.0 / c**2)
        total += prim(H) - prim(tr)
    return total


class FixedLineLaw:
    """The sampled fixed-line law: the next sample where the reaching law puts it (module doc).

    Same interface as the other laws (``start``, ``step``); the lumped-error observer is the
    one of ``tvsl_discrete``.

    Parameters
    ----------
    model : ControllerModel
        The controller's model (D^, C^, G^, F^).
    target : array_like or SetPoint
        q_d [rad].
    v_max, a_max, c_f : array_like
        Limits and line slope per joint [rad/s, rad/s^2, 1/s].
    sample_time : float
        T [s].
    reaching : {'constant_rate', 'saturated'}
    effort_limits : array_like, optional
        |u_i| limit [N m].
    """

    def __init__(self, model: ControllerModel, target, *, v_max, a_max, c_f, sample_time: float,
                 reaching: str = 'constant_rate', effort_limits=None):
        n = model.n
        if reaching not in REACHING_LAWS:
            raise DesignError(f'reaching = {reaching!r} must be one of {REACHING_LAWS}')
        if not (sample_time and sample_time > 0.0 and math.isfinite(sample_time)):
            raise DesignError(f'sample_time = {sample_time!r} must be > 0')
        self.model, self.data, self.n = model, model.create_data(), n
        self.reference = target if isinstance(target, SetPoint) else SetPoint(target)
        if self.reference.n != n:
            raise DesignError(f'target has {self.reference.n} values, the model has {n} joints')
        self.v_max = per_joint(v_max, 'v_max', n, positive=True)
        self.a_max = per_joint(a_max, 'a_max', n, positive=True)
        self.c_f = per_joint(c_f, 'c_f', n, positive=True)
        self.reaching = reaching
        self.T = float(sample_time)
        self.saturate = EffortLimit(effort_limits, n)
        # the discrete TVSL's observer with its gains at no delay (tvsl_discrete.py AUTO_GAINS):
        # the two laws differ in their line and in the TVSL's inertia estimate (none here; at
        # D^ = D, the study's case, it stays at g ~ 1)
        _, bandwidth, window, horizon = auto_gains(0, self.T)
        self.observer = LumpedObserver(self.T, bandwidth, window, horizon)
        self._holding = None
        self.t0 = None
        self.designs: tuple[FixedLineDesign, ...] = ()

    def start(self, t0: float, q, dq) -> tuple[FixedLineDesign, ...]:
        """Begin a motion at (t0, q, dq); designs k per joint (constant_rate)."""
        q = np.asarray(q, dtype=float)
        q_d, _, _ = self.reference(0.0)
        designs = []
        for i, e0 in enumerate(q - q_d):
            if abs(e0) < 1e-12:
                designs.append(None)
                continue
            try:
                designs.append(design_fixed_line(e0, self.v_max[i], self.a_max[i], self.c_f[i],
                                                 self.reaching))
            except DesignError as exc:
                raise DesignError(f'{joint_label(self.model, i)}: {exc}') from None
        self.designs = tuple(designs)
        self._k = np.array([d.k if d is not None and math.isfinite(d.k) else 0.0
                            for d in designs])
        self.t0 = float(t0)
        return self.designs

    def step(self, t: float, q, dq, applied=None) -> ControlOutput:
        """Torque for the state (q, dq) sampled at t [s]; `applied` as for the discrete TVSL."""
        if self.t0 is None:
            self.start(t, q, dq)
        T, c = self.T, self.c_f
        tau = t - self.t0
        q_d, dq_d, _ = self.reference(tau)
        e, de = q - q_d, dq - dq_d
        s = de + c * e
        if self.reaching == 'constant_rate':
            target = np.sign(s) * np.maximum(np.abs(s) - self._k * T, 0.0)
        else:
            target = np.zeros(self.n)
        q_d1, dq_d1, _ = self.reference(tau + T)
        a = (target - (dq - dq_d1 + c * (q + T * dq - q_d1))) / (T + 0.5 * c * T * T)
        if self.reaching == 'saturated':
            a = np.clip(a, (-self.v_max - de) / T, (self.v_max - de) / T)
            a = np.clip(a, -self.a_max, self.a_max)
        m, data = self.model, self.data
        D = m.inertia(q, data)
        n_hat = m.nonlinear(q, dq, data) + m.friction_torque(dq)
        u = D @ a + n_hat
        held = self._holding if applied is None or self._holding is None else \
            np.asarray(applied, dtype=float)
        w = self.observer.update(tau, dq, D, n_hat, held)
        if w is not None:
            u = u + w
        u, sat = self.saturate(u)
        self._holding = u
        gain = self._k.copy() if self.reaching == 'constant_rate' else np.zeros(self.n)
        return ControlOutput(u, s, c.copy(), gain, q_d, dq_d, sat)
