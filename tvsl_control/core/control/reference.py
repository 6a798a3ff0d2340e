"""What the controller tracks: a set-point or a smooth trajectory q_d(t), measured from the motion start.

Paper 000 drives a set-point q_d. Paper 001 tracks time-varying positions but does not print
them; the `Sinusoid` here is the documented choice for its section 5 scenarios:
q_d,i(t) = offset_i + amplitude_i sin(w_i t + phase_i), smooth with analytic derivatives.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class ReferenceError(ValueError):
    """A reference definition breaks a rule (lengths, finiteness)."""


def _vec(x, name: str, n: int | None = None) -> np.ndarray:
    a = np.atleast_1d(np.asarray(x, dtype=float)).copy()
    if a.ndim != 1:
        raise ReferenceError(f'{name} must be a 1-D per-joint array')
    if n is not None and a.size == 1 and n > 1:
        a = np.full(n, a[0])
    if n is not None and a.size != n:
        raise ReferenceError(f'{name} has {a.size} values, expected one per joint ({n})')
    if not np.all(np.isfinite(a)):
        raise ReferenceError(f'{name} must be finite, got {a.tolist()}')
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SetPoint:
    """Constant target q_d [rad or m]; zero desired velocity and acceleration."""

    position: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, 'position', _vec(self.position, 'target_positions'))
        object.__setattr__(self, '_zero', np.zeros(self.position.size))

    @property
    def n(self) -> int:
        return self.position.size

    def __call__(self, t: float):
        """(q_d, dq_d, ddq_d) at time t [s] since the motion start."""
        return self.position, self._zero, self._zero


@dataclass(frozen=True)
class Sinusoid:
    """q_d,i(t) = offset_i + amplitude_i sin(frequency_i t + phase_i).

    Parameters
    ----------
    offset, amplitude : array_like
        [rad or m].
    frequency : array_like
        w_i [rad/s].
    phase : array_like
        [rad].
    """

    offset: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray

    def __post_init__(self):
        off = _vec(self.offset, 'reference.offset')
        n = off.size
        object.__setattr__(self, 'offset', off)
        object.__setattr__(self, 'amplitude', _vec(self.amplitude, 'reference.amplitude', n))
        object.__setattr__(self, 'frequency', _vec(self.frequency, 'reference.frequency', n))
        object.__setattr__(self, 'phase', _vec(self.phase, 'reference.phase', n))

    @property
    def n(self) -> int:
        return self.offset.size

    def __call__(self, t: float):
        arg = self.frequency * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        w = self.frequency
        return (self.offset + self.amplitude * s, self.amplitude * w * c,
                -self.amplitude * w * w * s)
