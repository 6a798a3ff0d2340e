r"""Stability region of the discrete TVSL loop (tvsl_discrete.py) under command delay and inertia
error.

The error model
---------------
Per joint, on the line's own sample and around the designed motion, the discrete law's loop is
linear in the deviations from that motion. With T the period, g = T + c T^2 / 2 ~ T, and

    kappa = D^ / D          the inertia estimate over the truth (one joint's share)
    rho   = exp(-steer_rate T)   s(k+1) = rho s(k) asked of the nominal model
    beta, h_j               the observer's low-pass and the taps of its least-squares line
                            through the last m filtered samples, H steps ahead (observer.py)
    d                       command_delay [periods]

let sigma_k = s_k / g, a_k the acceleration deviation held over [t_k, t_k+1], a^c_k the one the
law asks of its model at t_k (held over [t_k+d, t_k+d+1]) and w_k its lumped-error estimate
(per unit of D). Then

    sigma_{k+1} = sigma_k + a_k                                         (kinematics)
    a_{k+d}     = kappa a^c_k + w_k - w0_k                              (the plant; w0: d(t))
    r_k         = (1 - kappa) a_{k-1} + w0_{k-1}                        (what the observer sees)
    f_k         = f_{k-1} + beta (r_k - f_{k-1}),   w_k = sum_j h_j f_{k-j}
    sigma^_k    = sigma_k + sum_{j=1..d} [a^c_{k-j} + (w_{k-j} - w_k) / kappa]   (prediction)
    a^c_k       = -(1 - rho) sigma^_k                                   (steering)

The model error (D - D^) a enters through r_k one step late and comes back d + 1 steps later: a
loop of gain |1 - kappa| that the steering closes a second time. For d = 0, the deadbeat
steering (rho = 0) and the unfiltered one-sample observer (beta = 1, m = 1) its characteristic
polynomial is

    z^2 - (2 - 2 kappa) z + (1 - kappa)     (Jury: stable for 0 < kappa < 4/3),

and with the old one-step extrapolation (m = 2, H = 1) the region ends at D^/D = 1.14 (the onset
studies/robustness measured on the nonlinear loop: 1.143). With a delay the deadbeat law's
region shrinks to D^/D in [0.92, 1.11] at d = 1 and [0.94, 1.05] at d = 2 (with its prediction;
without it the loop oscillates at the sample rate even for D^ = D): its delay compensation is
exact only on the nominal model. A
longer window (the observer's gain at the Nyquist frequency, where these instabilities live,
falls as 1/m) and a steering slower than deadbeat (rho > 0) restore it, at the price of a slower
rejection of d(t). `spectral_radius` builds the model's state matrix and returns the largest
|eigenvalue| (< 1: stable). tvsl_discrete.py's AUTO_GAINS are rows whose region covers D^/D in
[0.5, 2] with radius <= 0.97 ([0.28, 2.06] at d = 0, [0.075, 2.41] at d = 1, (0, 2.40] at d =
2); test_delay.py checks points inside and outside the region against the nonlinear closed loop.
"""
from __future__ import annotations

import numpy as np

from ..control.observer import line_taps


def state_matrix(delay: int, kappa: float, rho: float, beta: float = 1.0, window: int = 1,
                 horizon: float = 1.0) -> np.ndarray:
    """The error model's state matrix (module docstring), without the disturbance input.

    State: sigma_k, a_{k-1} .. a_{k-d-1}, a^c_{k-1} .. a^c_{k-d}, f_{k-1} .. f_{k-m},
    w_{k-1} .. w_{k-d}.
    """
    d, m = int(delay), int(window)
    h = line_taps(m, horizon)

    def step(x):
        i = 0
        sig = x[i]
        i += 1
        a = list(x[i:i + d + 1])
        i += d + 1
        ac = list(x[i:i + d])
        i += d
        fs = list(x[i:i + m])
        i += m
        wh = list(x[i:i + d])
        f = fs[0] + beta * ((1.0 - kappa) * a[0] - fs[0])
        f_all = [f] + fs[:m - 1]
        w = float(np.dot(h, f_all))
        sig_hat = sig
        for j in range(d):  # the commands in flight, the oldest first
            idx = d - 1 - j
            sig_hat += ac[idx] + (wh[idx] - w) / kappa
        ac_new = -(1.0 - rho) * sig_hat
        a_k = kappa * ac_new + w if d == 0 else kappa * ac[d - 1] + wh[d - 1]
        return np.array([sig + a_k, a_k] + a[:d] + ([ac_new] + ac[:d - 1] if d else [])
                        + f_all + ([w] + wh[:d - 1] if d else []))

    size = 1 + (d + 1) + d + m + d
    return np.column_stack([step(e) for e in np.eye(size)])


def spectral_radius(delay: int, kappa: float, rho: float, beta: float = 1.0, window: int = 1,
                    horizon: float = 1.0) -> float:
    """Largest |eigenvalue| of `state_matrix`: the loop is stable where it is < 1."""
    return float(np.max(np.abs(np.linalg.eigvals(
        state_matrix(delay, kappa, rho, beta, window, horizon)))))


def stable_range(delay: int, rho: float, beta: float = 1.0, window: int = 1,
                 horizon: float = 1.0, kappas=None) -> tuple[float, float]:
    """The smallest and largest D^/D of `kappas` (default 0.1 .. 4 by 0.01) that are stable."""
    ks = np.arange(0.1, 4.0001, 0.01) if kappas is None else np.asarray(kappas, dtype=float)
    ok = [k for k in ks if spectral_radius(delay, k, rho, beta, window, horizon) < 1.0]
    return (min(ok), max(ok)) if ok else (float('nan'), float('nan'))


def law_gains(law) -> tuple[float, float, int, float]:
    """(rho, beta, m, H) of a discrete TvslLaw, per step."""
    obs = law.observer
    return float(np.exp(-law.steer_rate * law.T)), obs.beta, obs.window, obs.horizon
