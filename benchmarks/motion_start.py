"""Figure of a TVSL motion start on a 7-joint arm: what the controller's state callback spends
designing the new motion (issue 24: a motion start must not stall a 1 kHz loop)."""
from __future__ import annotations

import numpy as np

from tvsl_control.core.params.tables import build_law, controller_model
from tvsl_control.core.sim.scenario import load_scenario
from .harness import Result, Row, figure, median_p99, profile_text, time_calls

SCENARIO = 'xarm7'  # config/xarm7_tvsl.yaml: 7 joints, URDF effort limits (the torque search)
Q0 = [-0.5, -0.7, -0.4, 0.3, -0.5, 0.7, -0.4]  # its arm_sim initial_positions (at rest)


def _start_samples(controller: dict, q0, samples: int) -> np.ndarray:
    """Wall times [s] of `build_law` + `start` at rest at q0, as smc_controller's `_begin`
    does them (the nominal model built once, as the node keeps it)."""
    model = controller_model(controller)
    zero = np.zeros(len(q0))

    def one():
        law = build_law(controller, model=model, q_start=q0)
        law.start(0.0, q0, zero)
    return time_calls(one, samples=samples, warmup=3)


@figure('motion_start', title='A motion start on a 7-joint arm (xArm7): design time', order=12)
def motion_start(ctx) -> Result:
    samples = 20 if ctx.quick else 100
    sc = load_scenario(SCENARIO).controller
    q0 = np.array(Q0)
    ours = _start_samples(sc, q0, samples) * 1e3
    base = _start_samples({**sc, 'tvsl.torque_feasible': False}, q0, samples) * 1e3
    med, p99 = median_p99(ours)
    bmed, bp99 = median_p99(base)
    rows = [Row('motion start', 'xArm7 at rest, tvsl_discrete, torque-feasible lines', med, p99,
                'ms', 'the same start, section-3 lines only (tvsl.torque_feasible: false)',
                bmed, bp99, '<= 0.5 ms (half a 1 kHz period)', med <= 0.5, samples=samples)]
    model = controller_model(sc)
    prof = profile_text(lambda: [build_law(sc, model=model, q_start=q0).start(0.0, q0,
                                                                              np.zeros(7))
                                 for _ in range(5)], top=10)
    details = f"""
Method: `build_law` + `law.start` at rest at `config/xarm7_tvsl.yaml`'s q(0), as
smc_controller's motion start runs them inside its joint_states callback (the nominal model
kept across starts, as the node keeps it), {samples} calls after 3 of warm-up. Baseline: the
same start with `tvsl.torque_feasible: false` (paper 000's lines, no search for the largest
rates within the effort limits).

The torque-feasible search (core/design/torque.py) is nearly all of it. Two changes, the
designs equal to the bit (A, t_f, J, peak torque and its time per joint): the final peaks are
those `largest_scale` already refined (at lambda = 1 the same call ran twice), and
`designed_motion` evaluates eqs. (7)-(10) for all joints at once. Measured in one session on a
loaded host (15 starts each, medians): 12.6 ms before, 6.8 ms after the first, 3.8 ms after
both. A live target's trial start in the parameter callback no longer runs the search at all
(it can never refuse a motion). What is left misses half a 1 kHz period: the design of a new
motion off the control path is still to do (docs/architecture.md, "Still to do").

Profile of 5 starts (cProfile, tottime):

```
{prof}
```
"""
    return Result(rows, details)
