"""core.sim.metrics against independent references: signals whose ITAE (eq. 11, as the module
discretises it), peak windowed acceleration and largest rise of |e| are known in closed form.

Every check is to 1e-9 (relative, or absolute on O(1) figures): the closed forms below are exact
for the sampled signals, so what is left is floating-point rounding (~1e-15 per operation, a few
thousand operations), six orders below the tolerance; any change of the discretisation (a
rectangle instead of the trapezoid, a window one sample off, a rise measured from the first
sample only) moves these figures by 4e-6 (relative) or more.
"""
import math

import numpy as np
import pytest

from tvsl_control.core.sim import metrics as mx


def _exp_signal(e0=(math.pi, -math.pi / 3), a=(1.3, 4.0), h=0.002, n=3001):
    t = h * np.arange(n)
    e = np.column_stack([c * np.exp(-k * t) for c, k in zip(e0, a)])
    return t, e


def _trapezoid_itae_of_exp(e0, a, h, n):
    """sum_{k<n-1} h/2 (y_k + y_{k+1}), y_k = t_k |e0| r^k, t_k = k h, r = exp(-a h), in closed
    form: h (S_N - y_0/2 - y_N/2) with S_N = sum_{k<=N} y_k = h |e0| r (1 - (N+1) r^N + N r^(N+1))
    / (1 - r)^2, N = n - 1 (the arithmetic-geometric series)."""
    r = math.exp(-a * h)
    N = n - 1
    S = h * abs(e0) * r * (1 - (N + 1) * r ** N + N * r ** (N + 1)) / (1 - r) ** 2
    y_N = N * h * abs(e0) * r ** N
    return h * (S - 0.5 * y_N)          # y_0 = 0


def test_itae_of_a_sampled_exponential_is_the_closed_form_trapezoid():
    e0, a, h, n = (math.pi, -math.pi / 3), (1.3, 4.0), 0.002, 3001
    t, e = _exp_signal(e0, a, h, n)
    want = [_trapezoid_itae_of_exp(c, k, h, n) for c, k in zip(e0, a)]
    np.testing.assert_allclose(mx.itae(t, e), want, rtol=1e-9, atol=0)
    # and the continuous integral, e0/a^2 (1 - (1 + a t_end) exp(-a t_end)), within the
    # trapezoid's O(h^2) error (h^2/12 |f'(t_end) - f'(0)| = 3.3e-7 |e0|): a rectangle rule
    # (error O(h), ~1e-3 here) would be far outside
    t_end = t[-1]
    cont = [abs(c) / k ** 2 * (1 - (1 + k * t_end) * math.exp(-k * t_end)) for c, k in zip(e0, a)]
    np.testing.assert_allclose(mx.itae(t, e), cont, rtol=0, atol=h ** 2 / 12 * math.pi * 1.01)
    # through evaluate (the accumulator the report uses), in one piece and in uneven pieces
    m = mx.evaluate(t, e, np.zeros_like(e), np.zeros_like(e), np.zeros_like(e))
    np.testing.assert_allclose(m.itae, want, rtol=1e-9, atol=0)
    acc = mx.MetricsAccumulator()
    for lo, hi in ((0, 1), (1, 17), (17, 1500), (1500, n)):
        acc.add(t[lo:hi], e[lo:hi], np.zeros_like(e[lo:hi]))
    np.testing.assert_allclose(acc.result().itae, want, rtol=1e-9, atol=0)


def test_itae_counts_time_from_the_motion_start():
    """evaluate shifts t so that the first sample is t = 0: a motion starting at t = 100 s has
    the ITAE of the same samples starting at 0 (not 100 x |e| more)."""
    e0, a, h, n = (math.pi, -math.pi / 3), (1.3, 4.0), 0.002, 3001
    t, e = _exp_signal(e0, a, h, n)
    m = mx.evaluate(t + 100.0, e, np.zeros_like(e), np.zeros_like(e), np.zeros_like(e))
    want = [_trapezoid_itae_of_exp(c, k, h, n) for c, k in zip(e0, a)]
    np.testing.assert_allclose(m.itae, want, rtol=1e-9, atol=0)
    assert m.t0 == 100.0 and m.duration == pytest.approx((n - 1) * h, abs=1e-9)


def test_windowed_acceleration_of_a_sampled_sinusoid_peaks_at_the_closed_form():
    """v = V sin(w t + phi): the mean acceleration over [t, t + W] is
    2 V cos(w (t + W/2) + phi) sin(w W / 2) / W; phi puts the window centred on sample 50 on the
    crest, so the peak over the sampled starts is exactly 2 V sin(w W / 2) / W."""
    h, W, V, w = 0.002, mx.ACCELERATION_WINDOW, 1.7, 40.0
    t = h * np.arange(2001)
    phi = -w * (t[50] + W / 2)
    v = V * np.sin(w * t + phi)
    ts, dde = mx.windowed_acceleration(t, v)
    # starts: every sample at least one window before the end (W = 10 samples)
    assert ts.size == t.size - 10
    want_each = 2 * V * np.cos(w * (ts + W / 2) + phi) * math.sin(w * W / 2) / W
    np.testing.assert_allclose(dde[:, 0], want_each, rtol=0, atol=1e-9)
    peak = 2 * V * math.sin(w * W / 2) / W
    assert np.max(np.abs(dde)) == pytest.approx(peak, rel=1e-9)
    # the report's figure (dq - dq_d through evaluate) is the same peak
    z = np.zeros_like(v)
    m = mx.evaluate(t, z, v, z, z)
    assert m.max_abs_acceleration[0] == pytest.approx(peak, rel=1e-9)
    # it is not the instantaneous peak V w (the window is what the README prints)
    assert peak < 0.98 * V * w       # sin(0.4) / 0.4 = 0.974


def test_windowed_acceleration_interpolates_between_samples():
    """v = a1 min(t, t1) (accelerate, then cruise), sampled at 3 ms with a 20 ms window (not a
    multiple of the period): v is linear between samples, so the interpolation is exact and
    every window wholly in the ramp gives a1, the peak; a window straddling t1 gives
    a1 (t1 - t) / W."""
    h, W, a1, t1 = 0.003, mx.ACCELERATION_WINDOW, 3.5, 0.3
    t = h * np.arange(201)
    v = a1 * np.minimum(t, t1)
    ts, dde = mx.windowed_acceleration(t, v)
    want = a1 * (np.minimum(ts + W, t1) - np.minimum(ts, t1)) / W
    np.testing.assert_allclose(dde[:, 0], want, rtol=0, atol=1e-9)
    assert np.max(dde) == pytest.approx(a1, rel=1e-9)
    # the last start is the last sample at least W before the end: t[-1] - W = 0.58 -> 0.579
    assert ts[-1] == pytest.approx(0.579, abs=1e-12)
    acc = mx.MetricsAccumulator()
    for lo, hi in ((0, 3), (3, 4), (4, 120), (120, 201)):
        z = np.zeros(hi - lo)
        acc.add(t[lo:hi], z, v[lo:hi])
    assert acc.result().max_abs_acceleration[0] == pytest.approx(a1, rel=1e-9)


def _rise_brute_force(e):
    """max over k >= j of |e_k| - |e_j|: the definition, O(n^2)."""
    a = np.abs(e)
    return max(a[k] - a[:k + 1].min() for k in range(a.size))


def test_largest_rise_of_closed_form_signals():
    h = 0.002
    t = h * np.arange(3001)
    # a monotone fall never rises
    _, e = _exp_signal()
    np.testing.assert_array_equal(mx.largest_rise(e), [0.0, 0.0])
    # E sin(w t) with zeros and crests on samples (w t_k = k pi / 250): |e| rises from 0 to E
    E = 0.37
    s = E * np.sin(np.pi * np.arange(3001) / 250)
    assert mx.largest_rise(s) == pytest.approx(E, rel=1e-9)
    # a decaying oscillation e0 exp(-a t) cos(w t), zero at t = pi / (2 w) (sample 125): the
    # largest rise is from that zero to the largest |e| after it
    w, a = np.pi / (250 * h), 0.8
    d = 1.2 * np.exp(-a * t) * np.cos(w * t)
    want = np.max(np.abs(d[125:])) - abs(d[125])
    assert abs(d[125]) < 1e-15
    assert mx.largest_rise(d) == pytest.approx(want, rel=1e-9)
    assert _rise_brute_force(d) == pytest.approx(want, rel=1e-9)
    # a rise that starts from a dip that is not a zero, and later falls: 1, 0.2, 0.9, 0.5, 0.95
    p = np.array([1.0, -0.2, 0.9, 0.5, -0.95, 0.1])
    assert mx.largest_rise(p) == pytest.approx(0.75, rel=1e-12)
    # through the accumulator in pieces (a dip in one piece, its rise in the next)
    acc = mx.MetricsAccumulator()
    z = np.zeros(d.size)
    for lo, hi in ((0, 100), (100, 126), (126, d.size)):
        acc.add(t[lo:hi], d[lo:hi], z[lo:hi])
    assert acc.result().largest_rise[0] == pytest.approx(want, rel=1e-9)
