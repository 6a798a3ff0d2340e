"""Paper 001's design: the rules of Gao's reaching law (15), the quasi-sliding band (17), the
sampling-time bound T_max (34) and the terminal power p = p1/p2 (38) of DTSMC.

Paper 000's design (the switching lines' rates) is tvsl_lines.py.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import DesignError

__all__ = ['DesignError', 'check_fractional_power', 'check_reaching_law', 'quasi_sliding_band',
           'sample_time_bound']


def check_reaching_law(h, T: float) -> None:
    """Rules of Gao's reaching law (15): h > 0, T > 0 and 1 - h T > 0 for every joint."""
    h = np.atleast_1d(np.asarray(h, dtype=float))
    if not (T > 0.0 and math.isfinite(T)):
        raise DesignError(f'sample time T = {T!r} s must be positive and finite')
    if np.any(~np.isfinite(h)) or np.any(h <= 0.0):
        raise DesignError(f'h = {h.tolist()}: the reaching rate h_i must be positive (eq. 15)')
    bad = np.flatnonzero(1.0 - h * T <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise DesignError(f'1 - h T = {1.0 - h[i] * T:.6g} <= 0 for joint {i + 1} '
                          f'(h = {h[i]:g}, T = {T:g} s): eq. (15) needs 1 - h T > 0')


def quasi_sliding_band(epsilon, h, T: float) -> np.ndarray:
    """Band width Delta_i = eps_i T / (1 - h_i T) of eq. (17) [rad/s].

    Raises
    ------
    DesignError
        If 1 - h T <= 0 or T <= 0.
    """
    check_reaching_law(h, T)
    epsilon = np.asarray(epsilon, dtype=float)
    return epsilon * T / (1.0 - np.asarray(h, dtype=float) * T)


def sample_time_bound(band, epsilon_max, h, delta_a) -> float:
    """T_max of eq. (34): min_i 2 Delta_i / (eps_i max + h_i Delta_i + delta_Ai) [s].

    Parameters
    ----------
    band : array_like
        Required steady-state bound Delta_i max on |s_i| [rad/s] (Remark 4: "select the
        oscillation range").
    epsilon_max : array_like
        Largest switching gain eps_i in steady state [rad/s^2].
    h, delta_a : array_like
        Reaching rate [1/s] and delta_Ai of eq. (31) [rad/s^2].
    """
    band, epsilon_max, h, delta_a = (np.asarray(x, dtype=float)
                                     for x in (band, epsilon_max, h, delta_a))
    if np.any(band <= 0.0):
        raise DesignError(f'band = {band.tolist()}: Delta_i max must be positive (eq. 34)')
    return float(np.min(2.0 * band / (epsilon_max + h * band + delta_a)))


def check_fractional_power(p: float, max_denominator: int = 99) -> tuple[int, int]:
    """p = p1 / p2 with odd p1 < p2 (eq. 38); returns (p1, p2).

    Raises
    ------
    DesignError
        If p is not in (0, 1) or not a ratio of odd integers with denominator <= max_denominator.
    """
    from fractions import Fraction

    if not (0.0 < p < 1.0):
        raise DesignError(f'p = {p!r}: the terminal power must lie in (0, 1) (eq. 38)')
    frac = Fraction(p).limit_denominator(max_denominator)
    if abs(float(frac) - p) > 1e-12 or frac.numerator % 2 == 0 or frac.denominator % 2 == 0:
        raise DesignError(f'p = {p!r}: must be p1/p2 with odd integers 0 < p1 < p2 (eq. 38), '
                          f'e.g. 3/5')
    return frac.numerator, frac.denominator
