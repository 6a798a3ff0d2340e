"""A motion start off the control path (issue 24), in-process and deterministic.

smc_controller designs a new motion in a thread while the running motion answers
(nodes/motion_start.py): `TvslLaw.prepare` searches the torque-feasible rates there, and the
`start` that follows at the take must be the start it replaces. In real time the first command
of a motion can still act a period or two late (a loaded host); the discrete TVSL's lines then
wait for it (`DiscreteTvslLaw._late_start`) instead of leaving without the arm. The node side
(the thread, the hold answers, a live target at 1 kHz) is test_live_target.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from tvsl_control.core.control import tvsl_discrete
from tvsl_control.core.design.moving_start import AT_REST_JOIN, design_through
from tvsl_control.core.design.tvsl_lines import design_line
from tvsl_control.core.params.tables import build_law, controller_model
from tvsl_control.core.sim.loop import simulate
from tvsl_control.core.sim.metrics import evaluate
from tvsl_control.core.sim.scenario import build_plant, load_scenario

T = 1e-3
A_MAX = 1.5  # config/xarm7_tvsl.yaml


def _xarm7(delay: int = 1, kappa: float = 1.0):
    sc = load_scenario('xarm7').with_overrides(
        plant={'sample_time': T, 'disturbance.amplitude': [0.0] * 7},
        controller={'sample_time': T, 'command_delay': delay, 'model_scale.inertia': kappa})
    return sc, build_plant(sc.plant), controller_model(sc.controller)


def test_a_rounding_residue_of_rest_is_a_start_at_rest():
    """A simulator's or drive's rest velocity (1e-17 rad/s) is no moving start: the design is
    the rest one (t_s = 0), so a live target from a hold keeps the torque-feasible rates."""
    rest = design_line(-0.4, 3.14, 1.5, 2.0)
    d, t_s = design_through(-0.4, 1e-17, 3.14, 1.5, 2.0)
    assert (d, t_s) == (rest, 0.0)
    # a real motion towards the target is still joined where it is
    d, t_s = design_through(-0.4, 0.05, 3.14, 1.5, 2.0)
    assert t_s > AT_REST_JOIN and d != rest
    sc, setup, model = _xarm7()
    q0 = setup.q0
    at_rest = build_law(sc.controller, model=model, q_start=q0)
    noisy = build_law(sc.controller, model=model, q_start=q0)
    assert at_rest.start(0.0, q0, np.zeros(7)) == noisy.start(0.0, q0, np.full(7, 1e-17))
    assert hasattr(noisy.designs[0], 'peak_torque')  # the torque-feasible lines


def test_a_prepared_start_is_the_start_it_replaces():
    """prepare(q) in the thread, start at the take: at the same state the designs equal to the
    bit those of a start that searched itself. At a state the arm reached meanwhile (a held
    arm's 1e-9, or an arm still on its previous motion's final line: 1.4e-3 of e(0) measured)
    the start keeps the prepared rate factor on its own section-3 lines: a_max and v_max exactly
    as its own search, the rates within the peak torque's change of it (under 1e-3 here);
    beyond PREPARED_RTOL it searches for its own state."""
    from tvsl_control.core.control.tvsl import PREPARED_RTOL
    from tvsl_control.core.design.torque import peak_torques
    sc, setup, model = _xarm7()
    lim = list(model.effort_limits)
    lim[0] = 0.3  # joint 1's peak is 0.386 N m and its static torque 0: the search binds
    sc = sc.with_overrides(controller={'effort_limits': lim})
    q0, zero = setup.q0, np.zeros(7)
    q_d = np.array(sc.controller['target_positions'])
    e0 = q0 - q_d
    searched = build_law(sc.controller, model=model, q_start=q0).start(0.0, q0, zero)
    assert searched[0].branch == 'torque'
    for rel in (0.0, 1e-9, 1.4e-3, 0.99 * PREPARED_RTOL, 1.01 * PREPARED_RTOL):
        q = q0 + rel * e0
        law = build_law(sc.controller, model=model, q_start=q0)
        law.prepare(q0, zero)
        assert law._prepared is not None
        got = law.start(0.0, q, zero)
        assert law._prepared is None  # taken or dropped
        own = build_law(sc.controller, model=model, q_start=q).start(0.0, q, zero)
        if rel == 0.0:
            assert got == searched
        elif rel <= PREPARED_RTOL:
            assert got != own
            for g, o in zip(got, own):
                assert (g.e0, g.paper_A, g.branch) == (o.e0, o.paper_A, o.branch)
                assert g.A <= g.paper_A and abs(g.A - o.A) <= max(2.0 * rel, 1e-12) * o.A
            # the acceleration bound of section 3 holds as in its own start
            assert all(g.A * abs(g.e0) <= g.a_max * (1 + 1e-12) for g in got)
            peak, _ = peak_torques(model, got, q_d)
            assert np.all(peak <= np.array(lim) * (1.0 + 2.0 * rel)), (rel, peak / lim)
        else:
            assert got == own != searched


def test_a_rescaled_start_names_its_own_section3_branch():
    """A drift across a branch boundary of section 3 (the prepared start velocity-limited,
    its own start acceleration-limited): where the torque limit does not bind, the rescaled
    line is named by its own section-3 branch, not the prepared one's; where it binds,
    'torque'."""
    from tvsl_control.core.control.tvsl import _rescaled
    from tvsl_control.core.design.torque import TorqueLineDesign
    new = design_line(-0.2, 3.14, 1.5, 2.0)
    old = design_line(-0.4, 0.4, 1.5, 2.0)
    assert (old.branch, new.branch) == ('v1', 'a')
    for branch, want in ((old.branch, new.branch), ('torque', 'torque')):
        prepared = TorqueLineDesign(A=old.A, t_f=old.t_f, itae=old.itae, branch=branch,
                                    e0=old.e0, v_max=old.v_max, a_max=old.a_max, c_f=old.c_f,
                                    peak_torque=1.0, peak_time=0.1, effort_limit=2.0,
                                    paper_A=old.A, paper_branch=old.branch)
        got, = _rescaled(([old], [prepared]), [new])
        assert (got.branch, got.paper_branch, got.A) == (want, new.branch, new.A)


def test_a_start_elsewhere_searches_again():
    """A prepared design for another start (the arm moved meanwhile) is not taken: the start
    searches for its own state, and its designs are those of a law never prepared."""
    sc, setup, model = _xarm7()
    q0, zero = setup.q0, np.zeros(7)
    q1 = q0 + 0.05
    own = build_law(sc.controller, model=model, q_start=q1).start(0.0, q1, zero)
    law = build_law(sc.controller, model=model, q_start=q1)
    law.prepare(q0, zero)
    got = law.start(0.0, q1, zero)
    assert got == own
    q_d = np.array(sc.controller['target_positions'])
    assert [d.e0 for d in got] == pytest.approx((q1 - q_d).tolist(), abs=1e-6)


def _run(sc, setup, model, first_delay: int, delay: int):
    N = 1501
    d = np.full(N, delay, dtype=int)
    d[0] = first_delay
    law = build_law(sc.controller, model=model, q_start=setup.q0)
    r = simulate(setup.model, law, sample_time=T, duration=(N - 1) * T, q0=setup.q0,
                 substeps=4, effort_limits=setup.effort_limits, command_delay=d)
    m = evaluate(r.t, r.q, r.dq, r.q_d, r.dq_d, r.u)
    return float(np.max(m.max_abs_acceleration) / A_MAX), m.itae, law.late_starts


@pytest.mark.parametrize('delay', [0, 1])
def test_a_late_first_command_keeps_the_acceleration_bound(delay, monkeypatch):
    """The first command acting 1-3 periods later than declared (the arm braked or held
    meanwhile): the peak of the report's 20 ms windowed |dde| stays that of the start on
    time (0.9994 a_max here), the lines move back one period per period late, and the ITAE
    grows by the wait (~0.2 % per period). Without the wait one period late gave 1.049
    a_max -- the report's 1.02 broken, as a live target in real time broke it."""
    sc, setup, model = _xarm7(delay)
    on_time, itae0, shifts = _run(sc, setup, model, delay, delay)
    assert shifts == 0
    assert on_time < 1.0
    for late in (1, 2, 3):
        peak, itae, shifts = _run(sc, setup, model, delay + late, delay)
        assert shifts == late
        assert peak <= on_time + 1e-3
        assert np.all(itae >= itae0) and np.all(itae <= itae0 * (1 + 3e-3 * late))
    monkeypatch.setattr(tvsl_discrete, 'MAX_LATE_START', 0)  # the lines leave without the arm
    peak, _, shifts = _run(sc, setup, model, delay + 1, delay)
    assert shifts == 0 and peak > 1.04


def test_a_moving_start_has_nothing_to_prepare():
    """A moving start keeps the section-3 rates (moving_start.py): prepare leaves nothing for
    the start to take, and the start is the one of a law never prepared."""
    sc, setup, model = _xarm7()
    q0 = setup.q0
    q_d = np.array(sc.controller['target_positions'])
    dq = 0.05 * np.sign(q_d - q0)  # towards the target: joined where it is
    law = build_law(sc.controller, model=model, q_start=q0)
    law.prepare(q0, dq)
    assert law._prepared is None
    own = build_law(sc.controller, model=model, q_start=q0).start(0.0, q0, dq)
    assert law.start(0.0, q0, dq) == own


def test_the_design_thread_outlives_a_design_that_fails():
    """smc_controller's design thread (nodes/motion_start.py): a design that raises anything
    leaves no law (the take builds it in the callback, which reports why) and the thread
    serves the next one; a thread that died would leave every later target pending."""
    from tvsl_control.nodes.motion_start import Designer, MotionDesign
    sc, setup, model = _xarm7()
    q0, zero = setup.q0, np.zeros(7)

    def near(law, tau, q):
        return q
    designer = Designer()
    broken = designer.submit(MotionDesign(0, 'a', sc.controller, object(), q0, zero, None,
                                          near))
    good = designer.submit(MotionDesign(1, 'b', sc.controller, model, q0, zero, None, near))
    assert broken.ready.wait(30.0) and broken.law is None
    assert good.ready.wait(30.0) and good.law is not None
    assert good.law.start(0.0, q0, zero) == \
        build_law(sc.controller, model=model, q_start=q0).start(0.0, q0, zero)
    designer.done()
    designer.done()


@pytest.mark.parametrize('kappa', [0.5, 2.0])
def test_a_late_first_command_with_the_wrong_inertia(kappa):
    """D^ = kappa D: the arm's first period moves 1/kappa of the design's, far above the 0.1
    that tells a start (tvsl_discrete.STARTED), so a late first command is still found
    (one shift per period late) and costs at most 0.5 % of a_max beyond the model error's own
    peak (measured on time / 1 / 2 periods late: 1.0552 / 1.0552 / 1.0583 a_max at 0.5,
    1.1490 / 1.1490 / 1.1246 at 2, whose peak is not at the start; without the wait one
    period late gives 1.0866 at 0.5)."""
    sc, setup, model = _xarm7(1, kappa)
    on_time, _, shifts = _run(sc, setup, model, 1, 1)
    assert shifts == 0
    for late in (1, 2):
        peak, _, shifts = _run(sc, setup, model, 1 + late, 1)
        assert shifts == late
        assert peak <= on_time + 5e-3, (peak, on_time)

