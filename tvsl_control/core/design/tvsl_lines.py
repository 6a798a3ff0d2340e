"""Paper 000 section 3: the optimal rotation rate of each time-varying switching line.

Paper 000 (Bartoszewicz & Zuk) moves each error on the line s = de + c(t) e, c(t) = A t up to
t_f = c_f / A, then c_f. On the line the error is e0 exp(-A t^2 / 2) (eq. 7), then
e0 exp(c_f (c_f - 2 A t) / 2 A) (eq. 9). The ITAE J(A) of eq. 12 falls as A grows, so the optimal
A is the largest one for which the peak velocity (eq. 8/10) stays within v_max and the peak
acceleration A |e0| (section 3.2) within a_max. Eqs. (14)-(23) give it case by case; this module
implements those formulas literally, with e^B found by a bracketed root finder, and
`peak_velocity` / `peak_acceleration` give the closed-form peaks the tests hold them against.
Paper 001's design (band, T_max) is dsmc_band.py.
"""
from __future__ import annotations

import functools
import math
import sys
from dataclasses import dataclass

import numpy as np

from .errors import DesignError

__all__ = ['BRANCHES', 'DesignError', 'LineDesign', 'bisect_root', 'boundary_error', 'design_line',
           'design_lines', 'error_on_line', 'itae', 'itae_joined', 'peak_acceleration',
           'peak_velocity']

SQRT_E = math.sqrt(math.e)



#: Branch names: which case of paper 000 section 3 gave A_opt.
BRANCHES = {
    'a': 'acceleration limit, eq. (19)',
    'v1': 'velocity peak before t_f, eq. (14)',
    'v2': 'velocity never binding, A -> infinity (section 3.1)',
    'v3': 'velocity peak at t_f, eq. (16)',
    'torque': 'torque limit: rates of eqs. (14)-(23) scaled by a common factor (torque_design)',
}


@dataclass(frozen=True)
class LineDesign:
    """Optimal switching line of one joint (paper 000 section 3).

    Attributes
    ----------
    A : float
        Rotation rate of the line [1/s^2]; ``inf`` when the line may start at c_f (branch v2).
    t_f : float
        Time at which the line stops rotating, c_f / A [s].
    itae : float
        J(A) of eq. (12) [rad s^2 or m s^2].
    branch : str
        Case of section 3.3 that applied (a key of `BRANCHES`).
    e0, v_max, a_max, c_f : float
        The inputs [rad, rad/s, rad/s^2, 1/s].
    """

    A: float
    t_f: float
    itae: float
    branch: str
    e0: float
    v_max: float
    a_max: float
    c_f: float

    def as_dict(self) -> dict:
        return {'A': self.A, 't_f': self.t_f, 'itae': self.itae, 'branch': self.branch,
                'e0': self.e0, 'v_max': self.v_max, 'a_max': self.a_max, 'c_f': self.c_f}


def itae(A: float, e0: float, c_f: float, horizon: float = math.inf) -> float:
    """ITAE of the motion on the line, eq. (12); truncated at `horizon` [s] if finite.

    Parameters
    ----------
    A : float
        Rotation rate [1/s^2] (``inf``: the line is at c_f from t = 0).
    e0 : float
        Initial error [rad].
    c_f : float
        Final slope [1/s].
    horizon : float
        Upper limit of the integral (11) [s].
    """
    return itae_joined(A, e0, c_f, 0.0, horizon)


def itae_joined(A: float, e0: float, c_f: float, t_s: float,
                horizon: float = math.inf) -> float:
    """ITAE (11) of a motion joined at t_s [s] of the motion on the line from e0 (a start while
    moving, core/design/moving_start.py), with t counted from the join: int_0^H t |e(t + t_s)| dt, in
    closed form (t_s = 0: eq. 12, `itae`).

    Parameters
    ----------
    A, e0, c_f : float
        The line's rotation rate [1/s^2], its motion's (virtual) start error [rad] and final
        slope [1/s], as `itae`.
    t_s : float
        Where the motion is joined [s], 0 <= t_s.
    horizon : float
        Upper limit of the integral from the join [s].
    """
    e0, H = abs(e0), horizon
    t_f = 0.0 if math.isinf(A) else c_f / A
    out = 0.0
    end = min(H, t_f - t_s)
    if end > 0.0:
        # phase 1, e0 exp(-A tau^2 / 2) over tau in [t_s, t_s + end]: int (tau - t_s) e dtau
        a, b = t_s, t_s + end
        r = math.sqrt(A / 2.0)
        m1 = e0 / A * (math.exp(-A * a * a / 2.0) - math.exp(-A * b * b / 2.0))
        # (erfc: erf near 1 would lose the digits of the difference far along the Gaussian)
        m0 = e0 * math.sqrt(math.pi / (2.0 * A)) * (math.erfc(a * r) - math.erfc(b * r))
        out += m1 - t_s * m0
    start = max(0.0, t_f - t_s)
    if H > start:
        # phase 2, e0 exp(c_f^2 / 2A - c_f (u + t_s)) for u from the join: int u e du, the
        # exponents kept together (a small A does not overflow)
        k = (0.0 if math.isinf(A) else c_f * c_f / (2.0 * A)) - c_f * t_s

        def primitive(u):  # of u exp(k - c_f u)
            return 0.0 if math.isinf(u) else -math.exp(k - c_f * u) * (u / c_f + 1.0 / c_f**2)

        out += e0 * (primitive(H) - primitive(start))
    return out


def error_on_line(t, A, e0, c_f):
    """e(t), de(t), dde(t) of the motion on the line, eqs. (7)-(10) [rad, rad/s, rad/s^2].

    A, e0, c_f: one line's floats, or arrays of finite-A lines broadcast against t (several
    joints at once: t of shape (N, 1), the lines' of shape (n,))."""
    t = np.asarray(t, dtype=float)
    if np.ndim(A) == 0 and math.isinf(A):
        e = e0 * np.exp(-c_f * t)
        return e, -c_f * e, c_f * c_f * e
    t_f = c_f / A
    before = t < t_f
    e = np.where(before, e0 * np.exp(-A * t * t / 2.0),
                 e0 * np.exp(c_f * (c_f - 2.0 * A * t) / (2.0 * A)))
    de = np.where(before, -A * t * e, -c_f * e)
    dde = np.where(before, -A * e * (1.0 - A * t * t), c_f * c_f * e)
    return e, de, dde


def peak_velocity(A: float, e0: float, c_f: float) -> float:
    """max_t |de(t)| on the line (section 3.1) [rad/s]."""
    e0 = abs(e0)
    if math.isinf(A):
        return c_f * e0
    if A < c_f * c_f:  # t_m = 1/sqrt(A) < t_f = c_f / A
        return e0 * math.sqrt(A / math.e)
    return c_f * e0 * math.exp(-c_f * c_f / (2.0 * A))


def peak_acceleration(A: float, e0: float, c_f: float) -> float:
    """max_t |dde(t)| on the line, A |e0| at t = 0 (section 3.2) [rad/s^2]."""
    return A * abs(e0)


def _a_acc(e0, a_max):
    return a_max / e0  # eq. (19)


def _a_v1(e0, v_max):
    return math.e * v_max**2 / e0**2  # eq. (14)


def _a_v3(e0, v_max, c_f):
    return -c_f**2 / (2.0 * math.log(v_max / (c_f * e0)))  # eq. (16)


@functools.lru_cache(maxsize=256)
def boundary_error(v_max: float, a_max: float, c_f: float) -> float:
    """e^B of eq. (22): the root of A^a(e0) - A^v3(e0) in (v_max/c_f, sqrt(e) v_max/c_f) [rad].

    Found by bisection (the paper: "bisection or regula falsi") to the last bits of a double.
    At the left end A^v3 -> +inf and at the right end A^v3 = A^v1 = c_f^2 < A^a whenever
    c_f < a_max / (sqrt(e) v_max), so the bracket always holds a sign change there.
    Cached: it depends on a joint's limits only, and its ~50 halvings were two thirds of a
    7-joint motion start (a new target set live, inside the controller's 1 kHz loop).
    """
    lo, hi = v_max / c_f, SQRT_E * v_max / c_f

    def f(e0):
        return _a_acc(e0, a_max) - _a_v3(e0, v_max, c_f)

    eps = 1e-12 * lo
    a, b = lo * (1.0 + 1e-12) + eps, hi
    if not f(a) < 0.0 < f(b):
        raise DesignError(f'e^B bracket ({lo:g}, {hi:g}) holds no sign change of A^a - A^v3; '
                          f'eq. (22) needs c_f < a_max / (sqrt(e) v_max)')
    return bisect_root(f, a, b)


def bisect_root(f, a: float, b: float) -> float:
    """The root of `f` in [a, b] (f(a) < 0 < f(b)) by bisection, within 2 eps |root| (the
    rounding of f aside).

    Not scipy.optimize: importing it costs a node ~0.6 s of start-up (and the first motion of
    a controller that imported it lazily, 0.6 s without answers). ~50 halvings for eq. (22)'s
    bracket (less than a factor sqrt(e) wide), at most ~90 for fixed_line's twelve decades.
    """
    for _ in range(200):
        m = 0.5 * (a + b)
        if not a < m < b or b - a <= 4.0 * sys.float_info.epsilon * abs(m):
            return m
        if f(m) < 0.0:
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def _check_line_inputs(e0, v_max, a_max, c_f):
    if not math.isfinite(e0) or e0 == 0.0:
        raise DesignError(f'e_i(0) = {e0!r}: paper 000 eq. (2) needs a finite, nonzero initial error')
    if not c_f > 0.0 or math.isinf(c_f):
        raise DesignError(f'c_f = {c_f!r}: the final slope must be positive and finite (1/s)')
    if not v_max > 0.0:
        raise DesignError(f'v_max = {v_max!r}: the velocity limit must be positive (rad/s)')
    if not a_max > 0.0:
        raise DesignError(f'a_max = {a_max!r}: the acceleration limit must be positive (rad/s^2)')
    if math.isinf(v_max) and math.isinf(a_max):
        raise DesignError('v_max and a_max are both infinite: J(A) has no minimum (A -> infinity '
                          'with an unbounded acceleration)')


def design_line(e0: float, v_max: float, a_max: float, c_f: float) -> LineDesign:
    """Optimal rotation rate of one switching line, paper 000 eqs. (14)-(23).

    Parameters
    ----------
    e0 : float
        Initial error e_i(0) = q_i(0) - q_di [rad]; nonzero.
    v_max : float
        Velocity limit v_i max [rad/s]; ``inf`` for the acceleration-only problem (3.2).
    a_max : float
        Acceleration limit a_i max [rad/s^2]; ``inf`` for the velocity-only problem (3.1).
    c_f : float
        Final slope c_fi [1/s].

    Returns
    -------
    LineDesign

    Raises
    ------
    DesignError
        If an input breaks a rule (nonzero e0, positive limits and slope).
    """
    e0, v_max, a_max, c_f = float(e0), float(v_max), float(a_max), float(c_f)
    _check_line_inputs(e0, v_max, a_max, c_f)
    E = abs(e0)
    if math.isinf(v_max):  # section 3.2 alone
        A, branch = _a_acc(E, a_max), 'a'
    elif math.isinf(a_max):  # section 3.1 alone
        if E <= v_max / c_f:
            A, branch = math.inf, 'v2'
        elif E < SQRT_E * v_max / c_f:
            A, branch = _a_v3(E, v_max, c_f), 'v3'
        else:
            A, branch = _a_v1(E, v_max), 'v1'
    elif c_f >= a_max / (SQRT_E * v_max):  # eq. (21)
        if E <= math.e * v_max**2 / a_max:
            A, branch = _a_acc(E, a_max), 'a'
        else:
            A, branch = _a_v1(E, v_max), 'v1'
    else:  # eq. (22)
        if E <= boundary_error(v_max, a_max, c_f):
            A, branch = _a_acc(E, a_max), 'a'
        elif E <= SQRT_E * v_max / c_f:
            A, branch = _a_v3(E, v_max, c_f), 'v3'
        else:
            A, branch = _a_v1(E, v_max), 'v1'
    t_f = 0.0 if math.isinf(A) else c_f / A
    return LineDesign(A=A, t_f=t_f, itae=itae(A, E, c_f), branch=branch,
                      e0=e0, v_max=v_max, a_max=a_max, c_f=c_f)


def design_lines(e0, v_max, a_max, c_f) -> tuple[LineDesign, ...]:
    """`design_line` per joint; scalars broadcast to all joints."""
    e0, v_max, a_max, c_f = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=float))
                                                   for x in (e0, v_max, a_max, c_f)))
    out = []
    for i in range(e0.size):
        try:
            out.append(design_line(e0[i], v_max[i], a_max[i], c_f[i]))
        except DesignError as exc:
            raise DesignError(f'joint {i + 1}: {exc}') from None
    return tuple(out)
