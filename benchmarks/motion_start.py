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


def _take_samples(controller: dict, q0, samples: int) -> np.ndarray:
    """Wall times [s] of the take: `start` of a law whose torque-feasible design was prepared
    beforehand (`TvslLaw.prepare`, smc_controller's design thread), as the callback runs it."""
    model = controller_model(controller)
    zero = np.zeros(len(q0))
    laws = []
    for _ in range(samples + 3):
        law = build_law(controller, model=model, q_start=q0)
        law.prepare(q0, zero)
        laws.append(law)
    todo = iter(laws)
    return time_calls(lambda: next(todo).start(0.0, q0, zero), samples=samples, warmup=3)


@figure('motion_start', title='A motion start on a 7-joint arm (xArm7): design time', order=12)
def motion_start(ctx) -> Result:
    samples = 20 if ctx.quick else 100
    sc = load_scenario(SCENARIO).controller
    q0 = np.array(Q0)
    take = _take_samples(sc, q0, samples) * 1e3
    whole = _start_samples(sc, q0, samples) * 1e3
    base = _start_samples({**sc, 'tvsl.torque_feasible': False}, q0, samples) * 1e3
    med, p99 = median_p99(take)
    wmed, wp99 = median_p99(whole)
    bmed, bp99 = median_p99(base)
    rows = [Row('motion start', 'xArm7 at rest, tvsl_discrete, torque-feasible lines: the '
                'callback\'s part (start, the design prepared in the thread)', med, p99, 'ms',
                'the whole design in the callback (build_law + start with the search)', wmed,
                wp99, '<= 0.5 ms (half a 1 kHz period)', med <= 0.5, samples=samples),
            Row('motion start', 'the whole design (build_law + start with the search; in the '
                'thread in real time)', wmed, wp99, 'ms',
                'the same start, section-3 lines only (tvsl.torque_feasible: false)',
                bmed, bp99, samples=samples)]
    model = controller_model(sc)
    prof = profile_text(lambda: [build_law(sc, model=model, q_start=q0).start(0.0, q0,
                                                                              np.zeros(7))
                                 for _ in range(5)], top=10)
    details = f"""
Method: `build_law` + `law.start` at rest at `config/xarm7_tvsl.yaml`'s q(0) (the nominal model
kept across starts, as the node keeps it), {samples} calls after 3 of warm-up: the whole
design, which smc_controller runs in its joint_states callback in lockstep and without the
torque search. In real time a torque-feasible TVSL's new target is designed in the node's
`motion_design` thread (`build_law` + `TvslLaw.prepare`) while the running motion answers, and
the callback only takes it: `start` with the design prepared (first row; its baseline is the
whole design in the callback, as before). Second row: the whole design against the same start
with `tvsl.torque_feasible: false` (paper 000's lines, no search for the largest rates within
the effort limits).

The torque-feasible search (core/design/torque.py) is nearly all of the whole design. The
callback's part is the section-3 lines (`boundary_error`, eq. 22's root, is cached per
joint's limits: its ~50 halvings were two thirds of a start without the search) and the
prepared design checked to be for the same e(0). The thread shares Python's interpreter lock
with the loop (docs/architecture.md, "Still to do").

Profile of 5 whole designs (cProfile, tottime):

```
{{prof}}
```
"""
    return Result(rows, details.replace('{prof}', prof))
