"""core/control/trajectory.py: JTC's rules and splines, held to this file's own evaluation."""
from __future__ import annotations

import numpy as np
import pytest

from tvsl_control.core.params.tables import ParameterError, build_law
from tvsl_control.core.control.trajectory import (Spline, TrajectoryError, set_points, waypoints)

from test_trajectory_nodes import expected

J = ['a', 'b']


def pts(spec):
    return [(t, p, v, a, []) for t, p, v, a in spec]


CASES = {
    'linear': [(1.0, [1.0, -1.0], [], []), (1.5, [0.5, 0.0], [], []), (3.0, [2.0, 1.0], [], [])],
    'cubic': [(0.8, [1.0, -1.0], [0.5, 0.2], []), (1.5, [0.5, 0.0], [-0.3, 1.0], []),
              (3.0, [2.0, 1.0], [0.0, 0.0], [])],
    'quintic': [(0.8, [1.0, -1.0], [0.5, 0.2], [1.0, -2.0]),
                (1.5, [0.5, 0.0], [-0.3, 1.0], [0.0, 3.0]),
                (3.0, [2.0, 1.0], [0.0, 0.0], [0.0, 0.0])],
}
BEFORE = (np.array([0.2, 0.1]), np.array([0.3, -0.4]), np.array([0.5, 0.0]))


@pytest.mark.parametrize('kind', sorted(CASES))
@pytest.mark.parametrize('start', [0.0, 0.4, -0.9])
def test_spline_equals_an_independent_evaluation(kind, start):
    """Now, in the future (a stamp ahead: a longer first segment) and in the past (the sample
    jumps onto the trajectory, no segment from the state before), every 1 ms."""
    w = waypoints(J, J, pts(CASES[kind]))
    assert w.interpolation == kind
    s = Spline(w, start, BEFORE)
    worst = 0.0
    for t in np.arange(0.0, 4.0, 0.001):
        q, dq, _ = s(t)
        wq, wdq = expected(t, start, BEFORE, CASES[kind], kind)
        worst = max(worst, np.abs(q - wq).max(), np.abs(dq - wdq).max())
    assert worst < 1e-9
    np.testing.assert_array_equal(s(-0.1)[0], BEFORE[0])  # before the take-in: the state held
    np.testing.assert_array_equal(s(10.0)[0], CASES[kind][-1][1])
    np.testing.assert_array_equal(s(10.0)[1], 0.0)


def test_continuity_at_the_points_is_the_degree_s():
    """Quintic: q, dq, ddq continuous at every point (the first one's segment from the state
    before included); cubic: q and dq; linear: q."""
    h = 1e-7
    for kind, order in (('linear', 1), ('cubic', 2), ('quintic', 3)):
        w = waypoints(J, J, pts(CASES[kind]))
        s = Spline(w, 0.0, BEFORE)
        for t in w.times:
            for k in range(order):
                np.testing.assert_allclose(s(t - h)[k], s(t)[k], atol=1e-4, err_msg=(kind, t, k))
        if order < 3:  # one derivative up it jumps (so the check above can fail)
            jump = np.abs(s(w.times[1] - h)[order] - s(w.times[1])[order]).max()
            assert jump > 1e-2, (kind, jump)


def test_peak_acceleration_is_the_dense_maximum():
    s = Spline(waypoints(J, J, pts(CASES['quintic'])), 0.0, BEFORE)
    dense = np.max([np.abs(s(t)[2]) for t in np.linspace(0, 3, 30001)], axis=0)
    np.testing.assert_allclose(s.peak_acceleration(), dense, rtol=2e-3)


def test_names_map_in_any_order():
    w = waypoints(['b', 'a'], J, pts([(1.0, [2.0, 1.0], [0.0, 0.0], [])]))
    np.testing.assert_array_equal(w.positions[0], [1.0, 2.0])


REFUSED = [
    ('no joint names', [], [(1.0, [], [], [], [])]),
    ('duplicate joint names', ['a', 'a'], [(1.0, [0, 0], [], [], [])]),
    ('unknown joints', ['a', 'c'], [(1.0, [0, 0], [], [], [])]),
    ('partial joints', ['a'], [(1.0, [0], [], [], [])]),
    ('no points', J, []),
    ('positions missing', J, [(1.0, [], [0, 0], [], [])]),
    ('sizes differ', J, [(1.0, [0, 0], [0], [], [])]),
    ('non-finite value', J, [(1.0, [0, np.inf], [], [], [])]),
    ('time not increasing', J, [(1.0, [0, 0], [], [], []), (0.5, [0, 0], [], [], [])]),
    ('time not increasing', J, [(-1.0, [0, 0], [], [], [])]),
    ('accelerations without velocities', J, [(1.0, [0, 0], [], [0, 0], [])]),
    ('effort given', J, [(1.0, [0, 0], [], [], [1, 1])]),
    ('velocity at the end', J, [(1.0, [0, 0], [0, 1e-3], [], [])]),
    ('outside position limits', J, [(1.0, [0, -2.5], [], [], [])]),
]


@pytest.mark.parametrize('rule,names,points', REFUSED, ids=[r[0] for r in REFUSED])
def test_each_rule_refuses_naming_itself(rule, names, points):
    with pytest.raises(TrajectoryError) as exc:
        waypoints(names, J, points, lower=[-2.0, -2.0], upper=[2.0, 2.0])
    assert exc.value.rule == rule
    assert isinstance(exc.value, ValueError)


def test_set_points_start_where_the_segment_towards_them_starts():
    w = waypoints(J, J, pts(CASES['linear']))
    sp = set_points(w, 0.25)
    assert [t for t, _ in sp] == [0.25, 1.25, 1.75]
    np.testing.assert_array_equal(sp[2][1], [2.0, 1.0])
    with pytest.raises(TrajectoryError, match='nonzero velocity') as exc:
        set_points(waypoints(J, J, pts(CASES['cubic'])), 0.0)
    assert exc.value.rule == 'law cannot take it'
    # zero velocities are points at rest: taken
    zero = [(1.0, [1.0, 0.0], [0.0, 0.0], [])]
    assert len(set_points(waypoints(J, J, pts(zero)), 0.0)) == 1


def test_a_law_refuses_a_spline_it_cannot_take():
    """dsmc.band_max: eq. (34)'s T_max counts the spline's peak acceleration; a tvsl law takes
    set-points only."""
    names = ['joint1', 'joint2', 'joint3']
    fast = Spline(waypoints(names, names, [(0.05, [0.5, 0.0, 0.1], [0, 0, 0], [], []),
                                           (0.1, [0.0, 0.0, 0.1], [0, 0, 0], [], [])]),
                  0.0, (np.zeros(3), np.zeros(3), np.zeros(3)))
    p = {'law': 'dlsmc', 'model': 'scara_3dof', 'dsmc.band_max': [0.05]}
    with pytest.raises(ParameterError, match='T_max'):
        build_law(p, reference=fast)
    build_law({**p, 'dsmc.band_max': []}, reference=fast)
    with pytest.raises(ParameterError, match='set-point, not a spline'):
        build_law({'law': 'tvsl', 'model': 'scara_3dof'}, reference=fast)


def test_tracking_error_of_a_motion_read_in_pieces():
    """metrics: rms and peak |e| per joint (itae_report's rms_error, max_abs_error) are those
    of the whole motion when it arrives in pieces, as a bag is read."""
    from tvsl_control.core.sim.metrics import MetricsAccumulator, evaluate
    rng = np.random.default_rng(3)
    t = np.arange(500) * 0.002
    q, q_d = rng.normal(size=(500, 2)), rng.normal(size=(500, 2))
    whole = evaluate(t, q, q * 0, q_d, q_d * 0)
    e = q - q_d
    np.testing.assert_allclose(whole.rms_error, np.sqrt(np.mean(e**2, axis=0)), rtol=1e-12)
    np.testing.assert_array_equal(whole.max_abs_error, np.abs(e).max(axis=0))
    acc = MetricsAccumulator()
    for k in range(0, 500, 77):
        acc.add(t[k:k + 77], e[k:k + 77], e[k:k + 77] * 0)
    parts = acc.result()
    np.testing.assert_allclose(parts.rms_error, whole.rms_error, rtol=1e-12)
    np.testing.assert_array_equal(parts.max_abs_error, whole.max_abs_error)
