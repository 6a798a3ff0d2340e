"""The vectorised batch simulator against the single-run loop it batches (core/sim/loop.py).

Tolerances. The batch integrates the same equations in the same order (DSMC law as DsmcLaw
writes it, u held over T, classical RK4 on the same sub-steps, the same hybrid stick/slip
rule with crossing and breakaway times located to 1e-12 s); what differs is only how D, C, G
and q'' are computed: closed forms and an unpivoted elimination here, Pinocchio's CRBA /
RNEA / ABA there. Those agree to a few ulps (~1e-16 relative) per evaluation. Over the
500-1000 closed-loop steps of these tests the largest differences measured are 2e-14 rad in q,
3e-13 rad/s in dq and 5e-14 of max |u| (DLSMC), and 5e-11, 1e-9 and 2e-10 for DTSMC, whose
terminal power |e|^(3/5) has an unbounded slope at e = 0 and so magnifies rounding near the
surface. The asserts allow 1e-9 rad, 1e-7 rad/s and 1e-8 of max |u| (20-100x the largest
seen): tight enough that a wrong sign, a missed or misplaced friction event or a changed
equation (all >= 1e-4) fails at once. The friction cases are checked to have located
events, so the comparison covers stick/slip.
"""
import numpy as np
import pytest

from tvsl_control.core.sim.batch import (BatchResult, batch_from_scenario, monte_carlo_inputs,
                                     simulate_batch)
from tvsl_control.core.params.tables import build_law
from tvsl_control.core.sim.scenario import load_scenario

DURATION = 1.0
STICK_DURATION = 2.0  # joint 3 of the sticking case slides until it sticks at 1.38 s
Q_TOL, DQ_TOL, U_REL = 1e-9, 1e-7, 1e-8


def _single(sc, i=None, mc=None, substeps=1, duration=DURATION):
    """The single-run simulate of run i of Monte Carlo inputs `mc` (or the scenario as is)."""
    if mc is not None:
        a, b, c, f = mc['scale'][i]
        sc = sc.with_overrides(
            plant={'friction.viscous': mc['viscous'][i].tolist(),
                   'friction.coulomb': mc['coulomb'][i].tolist(),
                   'disturbance.amplitude': mc['amplitude'][i].tolist(),
                   'disturbance.frequency': mc['frequency'][i].tolist(),
                   'disturbance.phase': mc['phase'][i].tolist()},
            controller={'model_scale.inertia': a, 'model_scale.coriolis': b,
                        'model_scale.gravity': c, 'model_scale.friction': f})
    return sc.simulate(duration, substeps=substeps)


def _agree(batch: BatchResult, j, r):
    run = batch.run(j)
    np.testing.assert_array_equal(batch.t, r.t)
    assert np.max(np.abs(run['q'] - r.q)) <= Q_TOL
    assert np.max(np.abs(run['dq'] - r.dq)) <= DQ_TOL
    assert np.max(np.abs(run['u'] - r.u)) <= U_REL * np.max(np.abs(r.u))
    assert np.max(np.abs(run['s'] - r.s)) <= DQ_TOL
    np.testing.assert_allclose(batch.q_d, r.q_d, rtol=0, atol=1e-15)


@pytest.mark.parametrize('name', ['paper001_dlsmc', 'paper001_dtsmc'])
@pytest.mark.parametrize('substeps', [1, 4])
def test_nominal_scenario_matches_the_single_run(name, substeps):
    sc = load_scenario(name)
    r = _single(sc, substeps=substeps)
    b = batch_from_scenario(sc, runs=2, duration=DURATION, substeps=substeps)
    assert b.runs == 2 and b.events > 0        # Coulomb friction of eq. 49 switches
    for j in range(2):
        _agree(b, j, r)


@pytest.mark.parametrize('name', ['paper001_dlsmc', 'paper001_dtsmc'])
def test_each_monte_carlo_run_matches_its_single_run(name):
    """Per-run model errors, plant friction and disturbance, stepped together."""
    sc = load_scenario(name)
    mc = monte_carlo_inputs(4, seed=7)
    b = batch_from_scenario(sc, duration=DURATION, substeps=1, summary_from=1.0, **mc)
    assert b.runs == 4 and b.events > 0
    for i in range(4):
        _agree(b, i, _single(sc, i, mc))
    # the summaries are those of the recorded trajectories
    e = b.fields['q'] - b.q_d[:, None, :]
    late = b.t >= b.summary_from - 1e-12
    np.testing.assert_allclose(b.rms_error, np.sqrt(np.mean(e[late] ** 2, axis=0)), rtol=1e-12)
    np.testing.assert_allclose(b.max_abs_u, np.max(np.abs(b.fields['u']), axis=0), rtol=0)
    np.testing.assert_allclose(b.max_abs_s, np.max(np.abs(b.fields['s'][late]), axis=0), rtol=0)


def test_sticking_and_breakaway_match_the_single_run():
    """Joint 3 told to hold still against a 2 N Coulomb level: it slides, sticks (dq3
    exactly 0 for a stretch) and breaks away again; both loops agree on when."""
    sc = load_scenario('paper001_dlsmc').with_overrides(
        plant={'friction.coulomb': [0.2, 0.2, 2.0]},
        controller={'reference.amplitude': [1.0, 1.0, 0.0]})
    r = _single(sc, duration=STICK_DURATION)
    stuck = r.dq[:, 2] == 0.0
    assert 10 < np.count_nonzero(stuck) < stuck.size - 10   # sticks and moves
    b = batch_from_scenario(sc, runs=1, duration=STICK_DURATION, substeps=1)
    np.testing.assert_array_equal(b.run(0)['dq'][:, 2] == 0.0, stuck)
    _agree(b, 0, r)


def test_smooth_plant_boundary_layer_and_effort_limits():
    """No dry friction (plain RK4 path), boundary-layer switching, both effort limits."""
    sc = load_scenario('paper001_dtsmc').with_overrides(
        plant={'friction.coulomb': [0.0, 0.0, 0.0], 'effort_limits': [400.0, 150.0, 40.0]},
        controller={'dsmc.boundary': [0.01, 0.02, 0.01], 'effort_limits': [300.0, 200.0, 30.0]})
    r = _single(sc, substeps=2)
    assert np.max(np.abs(r.u[:, 0])) == pytest.approx(300.0)   # the limits bite
    b = batch_from_scenario(sc, runs=1, duration=DURATION, substeps=2)
    assert b.events == 0
    _agree(b, 0, r)


def test_record_nothing_keeps_the_summaries():
    sc = load_scenario('paper001_dlsmc')
    full = batch_from_scenario(sc, runs=1, duration=4.0, substeps=1)
    bare = batch_from_scenario(sc, runs=1, duration=4.0, substeps=1, record=())
    assert bare.fields == {}
    np.testing.assert_array_equal(bare.rms_error, full.rms_error)
    np.testing.assert_array_equal(bare.max_abs_u, full.max_abs_u)


def test_refuses_what_it_does_not_model():
    sc = load_scenario('paper000')
    law = build_law(sc.controller, q_start=[3.9, 1.5])
    with pytest.raises(ValueError, match='DLSMC / DTSMC'):
        simulate_batch('planar_2dof', law, sample_time=0.002, duration=0.1, q0=[3.9, 1.5])
    dl = load_scenario('paper001_dlsmc')
    law = build_law(dl.controller, q_start=[0.3, -0.3, 0.1])
    with pytest.raises(ValueError, match='number of runs'):
        simulate_batch('scara_3dof', law, sample_time=0.002, duration=0.1,
                       q0=np.zeros((3, 3)), amplitude=np.zeros((4, 3)))
    with pytest.raises(ValueError, match='record'):
        simulate_batch('scara_3dof', law, sample_time=0.002, duration=0.1, q0=[0, 0, 0],
                       record=('nonsense',))


# DTSMC one or two periods late amplifies rounding: in the single run itself, 4e-16 rad added to
# q0 grows to 6e-11 rad after 0.6 s and 1.6e-4 rad after 2 s (d = 1; 5e-9 at 1.4 s for d = 2),
# while without delay it stays about 3e-11. So its delayed runs are compared over 0.5 s (250
# steps, friction events included), where that growth is still below the tolerances.
DELAYED_DURATION = {'paper001_dlsmc': DURATION, 'paper001_dtsmc': 0.5}


@pytest.mark.parametrize('name', ['paper001_dlsmc', 'paper001_dtsmc'])
@pytest.mark.parametrize('delay', [1, 2])
def test_command_delay_matches_the_single_run(name, delay):
    """Answer k held over [t_{k+d}, t_{k+d+1}], brakes before: sim.simulate's schedule
    (core/sim/command_timing.py), so the first d steps hold the state and record u = 0."""
    sc = load_scenario(name).with_overrides(plant={'command_delay': delay})
    dur = DELAYED_DURATION[name]
    r = _single(sc, duration=dur)
    assert np.all(r.q[:delay + 1] == r.q[0]) and np.all(r.u[:delay] == 0.0)
    b = batch_from_scenario(sc, runs=2, duration=dur, substeps=1)
    assert b.events > 0
    for j in range(2):
        _agree(b, j, r)
    # and the delay is there: the ideal loop's run differs by far more than the tolerances
    ideal = batch_from_scenario(sc.with_overrides(plant={'command_delay': 0}), runs=1,
                                duration=dur, substeps=1)
    assert np.max(np.abs(ideal.run(0)['q'] - r.q)) > 1e3 * Q_TOL


def test_per_run_command_delay_matches_each_single_run():
    """One delay per run (0, 1, 2, 1) with per-run Monte Carlo inputs, stepped together."""
    sc = load_scenario('paper001_dlsmc')
    mc = monte_carlo_inputs(4, seed=3)
    delays = [0, 1, 2, 1]
    b = batch_from_scenario(sc, duration=DURATION, substeps=1, command_delay=delays, **mc)
    assert b.events > 0
    for i, d in enumerate(delays):
        _agree(b, i, _single(sc.with_overrides(plant={'command_delay': d}), i, mc))
    np.testing.assert_allclose(b.max_abs_u, np.max(np.abs(b.fields['u']), axis=0), rtol=0)


def test_command_delay_refused():
    sc = load_scenario('paper001_dlsmc')
    for bad, rule in [(-1, 'integers >= 0'), ([1, 2, 3], 'one per run'), (1.5, 'integers')]:
        with pytest.raises(ValueError, match=rule):
            batch_from_scenario(sc, runs=2, duration=0.01, command_delay=bad)
