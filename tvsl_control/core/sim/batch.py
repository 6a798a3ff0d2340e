r"""Vectorised batch simulation: many closed-loop runs of one law, stepped together with numpy.

Paper 001 asks how DLSMC / DTSMC behave under model errors and disturbances; a Monte Carlo of
that question is a thousand runs of the same loop with other numbers. One run at a time
(:func:`tvsl_control.core.sim.loop.simulate`) costs ~45 us of Python per step, almost all of it
numpy's per-call overhead on 3-vectors. Here every quantity carries a leading batch axis
``(B, n)``, so one numpy call serves all B runs and the per-run cost falls by two orders of
magnitude.

Each run has its own

* controller model errors ``D^ = a D, C^ = b C, G^ = c G, F^ = f F`` (``scale``, shape (B, 4)),
  and its own nominal friction (``nominal_viscous``, ``nominal_coulomb``);
* plant friction of eq. 49 (``viscous``, ``coulomb``, shape (B, n));
* disturbance ``d_i = A_i cos(w_i t + phi_i)`` (``amplitude``, ``frequency``, ``phase``);
* initial state ``q0``, ``dq0``.

The law (DLSMC or DTSMC, every gain), the reference, T and the plant's arm are shared.

Same equations as the single run
--------------------------------
The law is :class:`tvsl_control.core.control.dsmc.DsmcLaw` itself: its ``control`` on arrays of runs
(one row per run; the single run is one row), with each run's D^, C^ dq + G^ + F^ from the
closed forms and its factors; and the plant is the same sampled loop: u held over T, classical RK4 on
``substeps`` equal sub-steps, the disturbance at the stage times. D, C, G come from the closed
forms of :mod:`tvsl_control.core.dynamics.closed_form` (which the tests hold against Pinocchio to
1e-9; in practice they agree to rounding), the forward dynamics from an unpivoted symmetric
elimination (D is SPD).

Dry friction is the same hybrid model as :mod:`tvsl_control.core.sim.integrate` (the batched
plant and its stick/slip integrator are :mod:`tvsl_control.core.sim.batch_plant`). Not supported
(ValueError): static friction / Stribeck (not a parameter of the nodes either), TVSL laws,
URDF arms.

``command_delay`` (one for all runs or one per run) has `sim.simulate`'s meaning: the answer to
state k is held over [t_{k+d}, t_{k+d+1}], the arm held where it is (torque 0) until the first
answer takes effect.

Agreement with the single run (test/test_batch.py): the same settings give the same
trajectories, friction events included, to rounding: ~1e-14 rad in q for DLSMC, ~1e-11 for
DTSMC (its |e|^p magnifies rounding near e = 0), over 1000 steps.

Cost: 1000 runs of 10 s at T = 2 ms, substeps = 1, take ~8-10 s on the 2-core benchmark
machine, against ~230 s for the single-run loop (BENCHMARKS.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .batch_plant import BatchPlant, HybridIntegrator
from ..dynamics.closed_form import ClosedFormArm, closed_form_arm
from .command_timing import TimingError
from ..control.dsmc import DsmcLaw

__all__ = ['BatchResult', 'simulate_batch', 'batch_from_scenario', 'monte_carlo_inputs',
           'RECORDABLE']

RECORDABLE = ('q', 'dq', 'u', 's', 'gain')
"""Per-step fields that can be recorded (each costs N * B * n * 8 bytes)."""


@dataclass(frozen=True)
class BatchResult:
    """B closed-loop runs sampled at t_k = k T.

    t : (N,) [s]; ``fields[name]``: (N, B, n) for each recorded name of `RECORDABLE`;
    q_d, dq_d : (N, n) (shared reference). Summaries, (B, n), over the samples with
    t >= ``summary_from``: ``rms_error`` (of q - q_d), ``max_abs_s``; ``max_abs_u`` over the
    whole run; ``final_error`` = |q - q_d| at the last sample. ``events``: friction mode
    changes located (all runs).
    """

    t: np.ndarray
    fields: dict
    q_d: np.ndarray
    dq_d: np.ndarray
    rms_error: np.ndarray
    max_abs_s: np.ndarray
    max_abs_u: np.ndarray
    final_error: np.ndarray
    summary_from: float
    events: int

    @property
    def runs(self) -> int:
        return self.rms_error.shape[0]

    def run(self, i: int) -> dict:
        """The recorded fields of run i, each (N, n)."""
        return {k: v[:, i] for k, v in self.fields.items()}


# ============================================================== inputs

def _per_run(x, B, n, what):
    """x broadcast to a fresh (B, n) float array."""
    try:
        a = np.broadcast_to(np.asarray(x, dtype=float), (B, n))
    except ValueError:
        raise ValueError(f'{what} must broadcast to (runs, joints) = ({B}, {n}), '
                         f'got shape {np.shape(x)}') from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{what} must be finite')
    return np.array(a)


def _runs_of(*arrays) -> int:
    B = 1
    for a in arrays:
        if a is None:
            continue
        a = np.asarray(a)
        if a.ndim == 2 and a.shape[0] != 1:
            if B != 1 and a.shape[0] != B:
                raise ValueError(f'per-run inputs disagree on the number of runs '
                                 f'({B} vs {a.shape[0]})')
            B = a.shape[0]
    return B


def monte_carlo_inputs(runs: int, n: int = 3, seed: int = 0) -> dict:
    """Per-run inputs for a Monte Carlo of paper 001's section 5 around its nominal case.

    Model-error factors a, b, c, f uniform in [0.85, 1.0], [0.7, 1.0], [0.8, 1.0], [0.85, 1.0]
    (the paper's 0.95 / 0.8 / 0.9 / 0.95 are inside); disturbance amplitude uniform in
    [0, 0.4] N m, frequency in [1, 6] rad/s, phase in [-pi, pi]; plant friction viscous in
    [10, 14], Coulomb in [0.1, 0.3] (eq. 49: 12 and 0.2). Keyword arguments of
    `simulate_batch` / `batch_from_scenario`.
    """
    rng = np.random.default_rng(seed)
    lo = np.array([0.85, 0.7, 0.8, 0.85])
    return dict(
        scale=lo + (1.0 - lo) * rng.random((runs, 4)),
        amplitude=rng.uniform(0.0, 0.4, (runs, n)),
        frequency=rng.uniform(1.0, 6.0, (runs, n)),
        phase=rng.uniform(-math.pi, math.pi, (runs, n)),
        viscous=rng.uniform(10.0, 14.0, (runs, n)),
        coulomb=rng.uniform(0.1, 0.3, (runs, n)),
    )


# ============================================================== the controller's model per run

class _BatchNominal:
    """The controller's model of each run: D^ = a D, C^ dq + G^ + F^ = b C dq + c G + f (Fv^ dq
    + sgn(dq) Fc^) with D, C, G of the closed-form arm and the run's factors (B, 4) and nominal
    friction (B, n). What DsmcLaw.control needs of a model, for B runs at once."""

    def __init__(self, arm: ClosedFormArm, scale, nvisc, ncoul):
        self.arm = arm
        self.a, self.b, self.c, self.f = (scale[:, i:i + 1] for i in range(4))
        self.a3 = scale[:, 0:1, None]
        self.nvisc, self.ncoul = nvisc, ncoul

    def dynamics(self, q, dq):
        arm = self.arm
        D = arm.inertia(q)
        G = arm.gravity(q)
        cdq = arm.nonlinear(q, dq) - G
        n_hat = (self.b * cdq + self.c * G
                 + self.f * (self.nvisc * dq + np.sign(dq) * self.ncoul))
        return self.a3 * D, n_hat


# ============================================================== the loop

def _delays(command_delay, B):
    """command_delay as (B,) ints >= 0 (TimingError naming the rule otherwise)."""
    d = np.asarray(command_delay)
    if d.ndim > 1 or (d.ndim == 1 and d.size != B):
        raise TimingError(f'command_delay must be one integer or one per run ({B}), got '
                          f'shape {d.shape}')
    if d.size and (not np.all(np.isfinite(d)) or np.any(d != np.round(d)) or np.any(d < 0)):
        raise TimingError(f'command_delay = {command_delay!r} must be integers >= 0')
    return np.broadcast_to(d.astype(int), (B,)).copy()


class _HeldCommands:
    """The answers in flight per run: answer k takes effect at step k + d_b (`sim.simulate`'s
    schedule with one delay per run: answers never overtake one another, so a ring of the last
    max(d) + 1 answers is the whole schedule)."""

    def __init__(self, delays, n):
        self.delays = delays
        self.size = int(delays.max()) + 1 if delays.size else 1
        self.ring = None if self.size == 1 else np.zeros((self.size, delays.size, n))
        self.rows = np.arange(delays.size)

    def take(self, k, u):
        """(torque held over step k, (B, n); the runs that move (indices), None for all)."""
        if self.ring is None:
            return u, None
        self.ring[k % self.size] = u
        held = self.ring[(k - self.delays) % self.size, self.rows]
        braked = self.delays > k
        if not braked.any():
            return held, None
        held[braked] = 0.0
        return held, np.flatnonzero(~braked)


def simulate_batch(arm, law: DsmcLaw, *, sample_time: float, duration: float, q0, dq0=None,
                   scale=None, nominal_viscous=None, nominal_coulomb=None, viscous=None,
                   coulomb=None, amplitude=None, frequency=None, phase=None,
                   substeps: int = 1, effort_limits=None, record=('q', 'dq', 'u', 's'),
                   summary_from: float = 3.0, runs: int | None = None,
                   time_tol: float = 1e-12, command_delay=0) -> BatchResult:
    """Run B closed loops of `law` against the closed-form `arm` together.

    Parameters
    ----------
    arm : str or ClosedFormArm
        'scara_3dof' or 'planar_2dof' (the plant; its friction is `viscous`, `coulomb`).
    law : DsmcLaw
        The law every run uses (gains, reference, T, effort limits); its model supplies the
        default model errors (``model.scale``) and nominal friction.
    sample_time, duration : float
        T and the run length [s]; N = round(duration / T) + 1 samples, as `sim.simulate`.
    q0, dq0 : array_like, (n,) or (B, n)
    scale : array_like, (4,) or (B, 4)
        Controller factors (inertia, coriolis, gravity, friction) per run.
    nominal_viscous, nominal_coulomb : (n,) or (B, n)
        The controller's friction before its factor (default: the law model's).
    viscous, coulomb : (n,) or (B, n)
        The plant's friction of eq. 49 (default: the law model's arm friction).
    amplitude, frequency, phase : (n,) or (B, n)
        d_i(t) = A_i cos(w_i t + phi_i) (default: none).
    substeps : int
        RK4 sub-steps per period.
    effort_limits : (n,)
        The plant clips the held torque (as arm_sim does).
    record : tuple of str
        Per-step fields to keep, from `RECORDABLE` (memory: N B n 8 bytes each).
    summary_from : float
        Start [s] of the window of the rms-error and max|s| summaries.
    runs : int, optional
        B, when no per-run input has a batch axis.
    command_delay : int or array_like of int, (B,)
        d [periods], one for all runs or one per run, as `sim.simulate`'s: the answer to state
        k is held over [t_{k+d}, t_{k+d+1}]; before the first answer takes effect the run is
        held where it is (brakes, torque 0). The recorded ``u`` (and ``max_abs_u``) is the
        torque held over each step.
    """
    if not isinstance(law, DsmcLaw):
        raise ValueError(f'the batch simulator runs DLSMC / DTSMC laws, got {type(law).__name__}')
    arm = closed_form_arm(arm) if isinstance(arm, str) else arm
    n = arm.n
    if law.n != n:
        raise ValueError(f'law has {law.n} joints, arm {arm.name} has {n}')
    bad = set(record) - set(RECORDABLE)
    if bad:
        raise ValueError(f'cannot record {sorted(bad)}; recordable: {RECORDABLE}')
    model = law.model
    fr = model.base.friction
    if fr.static is not None:
        raise ValueError('the batch simulator has no static (Stribeck) friction')
    ms = model.scale
    default_scale = [ms.inertia, ms.coriolis, ms.gravity, ms.friction]
    B = runs if runs is not None else _runs_of(q0, dq0, scale, nominal_viscous,
                                                 nominal_coulomb, viscous, coulomb, amplitude,
                                                 frequency, phase)
    zeros = np.zeros(n)
    q = _per_run(q0, B, n, 'q0').copy()
    dq = _per_run(zeros if dq0 is None else dq0, B, n, 'dq0').copy()
    sc = np.asarray(default_scale if scale is None else scale, dtype=float)
    sc = np.ascontiguousarray(np.broadcast_to(sc, (B, 4)))
    if np.any(sc < 0.0) or not np.all(np.isfinite(sc)):
        raise ValueError('scale factors must be finite and >= 0')
    pv = lambda x, d, w: _per_run(d if x is None else x, B, n, w)
    plant = BatchPlant(arm, pv(viscous, fr.viscous, 'viscous'), pv(coulomb, fr.coulomb, 'coulomb'),
                   pv(amplitude, zeros, 'amplitude'), pv(frequency, zeros, 'frequency'),
                   pv(phase, zeros, 'phase'))
    if np.any(plant.visc < 0.0) or np.any(plant.coul < 0.0):
        raise ValueError('friction must be >= 0')
    nominal = _BatchNominal(arm, sc, pv(nominal_viscous, fr.viscous, 'nominal_viscous'),
                            pv(nominal_coulomb, fr.coulomb, 'nominal_coulomb'))
    integ = HybridIntegrator(plant, time_tol=time_tol)
    delays = _delays(command_delay, B)
    T = float(sample_time)
    if not (T > 0.0 and math.isfinite(T)):
        raise ValueError(f'sample_time must be > 0, got {sample_time}')
    nsub = int(substeps)
    if nsub < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps}')
    lim = None if effort_limits is None or not np.any(np.isfinite(effort_limits)) else \
        np.asarray(effort_limits, dtype=float)
    N = int(round(duration / T)) + 1
    fields = {k: np.empty((N, B, n)) for k in record}
    q_d_all, dq_d_all = np.empty((N, n)), np.empty((N, n))
    sum_e2 = np.zeros((B, n))
    count = 0
    max_s = np.zeros((B, n))
    max_u = np.zeros((B, n))
    reference = law.reference
    law_lim = law.saturate.limits if law.saturate.active else None
    dq_d_prev = np.asarray(reference(-T)[1], dtype=float)  # DsmcLaw.start's
    e = np.zeros((B, n))
    held = _HeldCommands(delays, n)
    for k in range(N):
        t = k * T
        q_d, dq_d, _ = reference(t)
        D, n_hat = nominal.dynamics(q, dq)
        u, s, gain = law.control(q, dq, q_d, dq_d, dq_d_prev, D, n_hat)  # one row per run
        dq_d_prev = dq_d
        if law_lim is not None:   # the law's saturation, then the plant's
            u = np.minimum(np.maximum(u, -law_lim), law_lim)
        if lim is not None:
            u = np.minimum(np.maximum(u, -lim), lim)
        u, moving = held.take(k, u)
        q_d_all[k], dq_d_all[k] = q_d, dq_d
        for name, arr in fields.items():
            arr[k] = {'q': q, 'dq': dq, 'u': u, 's': s, 'gain': gain}[name]
        e = q - q_d
        if t >= summary_from - 1e-12:
            sum_e2 += e * e
            count += 1
            np.maximum(max_s, np.abs(s), out=max_s)
        np.maximum(max_u, np.abs(u), out=max_u)
        if k + 1 < N:
            if moving is None:
                q, dq = integ.step(q, dq, u, t, T, nsub)
            elif moving.size:   # the braked runs stay where they are
                qm, dqm = integ.step(q[moving], dq[moving], u[moving], t, T, nsub,
                                     plant.take(moving))
                q, dq = q.copy(), dq.copy()
                q[moving], dq[moving] = qm, dqm
    rms = np.sqrt(sum_e2 / count) if count else np.full((B, n), np.nan)
    return BatchResult(t=np.arange(N) * T, fields=fields, q_d=q_d_all, dq_d=dq_d_all,
                       rms_error=rms, max_abs_s=max_s, max_abs_u=max_u,
                       final_error=np.abs(e), summary_from=float(summary_from),
                       events=integ.events)


def batch_from_scenario(scenario, runs: int | None = None, *, duration: float | None = None,
                        substeps: int | None = None, **per_run) -> BatchResult:
    """`simulate_batch` with a scenario's settings (as `Scenario.simulate`), per-run inputs
    (keywords of `simulate_batch`, e.g. from `monte_carlo_inputs`) overriding them."""
    from ..params.tables import build_law, build_plant
    setup = build_plant(scenario.plant)
    law = build_law(scenario.controller, q_start=setup.q0)
    name = setup.model.name
    dist = setup.disturbance
    fr = setup.model.friction
    kw = dict(q0=setup.q0, dq0=setup.dq0, viscous=fr.viscous, coulomb=fr.coulomb,
              amplitude=dist.amplitude, frequency=dist.frequency, phase=dist.phase,
              effort_limits=setup.effort_limits,
              command_delay=int(scenario.plant.get('command_delay', 0)))
    kw.update(per_run)
    dur = float(scenario.plant.get('duration') or 10.0) if duration is None else duration
    sub = int(scenario.plant.get('substeps', 4)) if substeps is None else substeps
    return simulate_batch(name, law, sample_time=setup.sample_time, duration=dur,
                          substeps=sub, runs=runs, **kw)
