"""bench/step_error.py: the one-period errors behind the closed-loop figure's case against an
adaptive sub-step count, checked against what RK4's order and the linear tail must give."""
import numpy as np
import pytest

from benchmarks.step_error import step_error_study
from tvsl_control.core.sim.scenario import load_scenario


@pytest.mark.parametrize('name', ['paper001_dlsmc', 'paper001_dtsmc'])
def test_local_errors_follow_rk4s_order_and_the_tail_removes_the_stiff_part(name):
    sc = load_scenario(name)
    run = sc.simulate(1.0, substeps=4)
    st = step_error_study(sc, run, stride=10)   # 50 periods
    e = {m: st.rk4[m].median for m in (1, 2, 4)}
    # RK4's local error is O(h^5): m sub-steps of T/m err m (1/m)^5 = 1/16 per halving. The
    # median period is smooth (events are rare), so the ratio sits near 16; [12, 22] leaves
    # room for the next-order terms at h * rate <= 0.34 and nothing for a wrong order (8 or 32)
    assert 12.0 < e[1] / e[2] < 22.0 and 12.0 < e[2] / e[4] < 22.0
    # the stiff viscous mode is there (rate x T measured 0.12-0.34 on this arm)
    assert 0.1 < st.stiff < 0.5
    # the exact linear tail removes the stiff linear part of the error (measured: the median
    # period's error 37-40x smaller); what is left is RK4's nonlinear error, still O(h^5):
    # measured 16-17x smaller per halving
    assert st.tail[1].median < e[1] / 20.0
    assert st.tail[2].median < st.tail[1].median / 8.0
    # the hindsight choice can only remove error, never add it
    assert st.rk4[4].total <= st.oracle <= st.rk4[1].total
