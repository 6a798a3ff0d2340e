"""External disturbance torques d(t) acting on the arm."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Disturbance:
    """Sinusoidal disturbance d_i(t) = A_i cos(w_i t + phi_i), per joint.

    Parameters
    ----------
    amplitude : array_like, shape (n,)
        A_i [N m for revolute joints, N for prismatic ones].
    frequency : array_like, shape (n,)
        w_i [rad/s].
    phase : array_like, shape (n,)
        phi_i [rad]. Paper 001's 0.2 sin(3t) is amplitude 0.2, frequency 3, phase -pi/2.
    """

    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray = field(default=None)

    def __post_init__(self):
        a = np.atleast_1d(np.asarray(self.amplitude, dtype=float))
        w = np.broadcast_to(np.asarray(self.frequency, dtype=float), a.shape).copy()
        p = np.zeros_like(a) if self.phase is None else np.broadcast_to(
            np.asarray(self.phase, dtype=float), a.shape).copy()
        object.__setattr__(self, 'amplitude', a)
        object.__setattr__(self, 'frequency', w)
        object.__setattr__(self, 'phase', p)

    @classmethod
    def none(cls, n: int) -> 'Disturbance':
        return cls(np.zeros(n), np.zeros(n), np.zeros(n))

    @property
    def bound(self) -> np.ndarray:
        """d_i max of paper 000: the largest |d_i(t)| [N m]."""
        return np.abs(self.amplitude)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.cos(self.frequency * t + self.phase)
