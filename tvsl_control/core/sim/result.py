"""One closed-loop motion, sampled: the result type of every run, simulated or read from a bag.

:func:`.loop.simulate` returns one; ``tvsl_control.report.runs_from_bag`` makes one per motion
of a bag and ``report.run_from_sim`` shifts a simulated one to its motion start, so the report,
the demo table and the plots take either. A batch of runs (core/sim/batch.py's
``BatchResult``) is not one run: it holds B runs' recorded fields and summaries at once.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import ACCELERATION_WINDOW, MotionMetrics, evaluate, windowed_acceleration

__all__ = ['SimResult']


@dataclass(frozen=True)
class SimResult:
    """A sampled closed-loop motion, arrays of shape (N,) or (N, n).

    t [s] (from a bag: from the motion start); q, dq [rad, rad/s] as the law saw them (its
    joints, in its order); u = torque held over the step that starts at t_k on those joints
    [N m]; s, c, gain, q_d, dq_d as in `ControlOutput`.

    Simulated runs also have: ddq = mean acceleration over the step that starts at t_k
    [rad/s^2]; saturated (bool); q_model, dq_model (N, n_model): the plant's whole state in
    the model's order (arm_sim's joint_states; the same arrays as q, dq when the law controls
    the model in its order); stop_steps (n_model,): steps each model joint ended on an end
    stop. None where a run does not have them (a bag's).

    names: the joints' names (empty: unnamed); t0: the stamp of the motion start [s].
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    u: np.ndarray
    s: np.ndarray
    c: np.ndarray
    gain: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq: np.ndarray | None = None
    saturated: np.ndarray | None = None
    q_model: np.ndarray | None = None
    dq_model: np.ndarray | None = None
    stop_steps: np.ndarray | None = None
    names: tuple = ()
    t0: float = 0.0

    def metrics(self, window: float = ACCELERATION_WINDOW) -> MotionMetrics:
        """ITAE, peaks and the windowed acceleration of the motion (core/sim/metrics.py)."""
        return evaluate(self.t, self.q, self.dq, self.q_d, self.dq_d, self.u, window=window)

    def windowed_acceleration(self, window: float = ACCELERATION_WINDOW):
        """The mean acceleration of the error over `window` [s] (metrics.windowed_acceleration)."""
        return windowed_acceleration(self.t, self.dq - self.dq_d, window)
