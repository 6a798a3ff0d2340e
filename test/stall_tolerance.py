"""What a host stall does to a real-time run, measured on the run's own record.

A shared CI host can stop any process for 0.1-0.5 s (a CI run: the controller, 0.33 s
mid-motion; reproduced with SIGSTOP). The plant then holds one command for the whole stall: a
*stale run* of hundreds of periods, which no law can steer through, so a real-time test's
bound on the motion (ITAE near eq. (12), a peak torque near the designed motion's) only holds
for a run whose stale runs are as short as the ones the law is tuned and held on -- the
loaded-host traces of tvsl_control/data/timing (longest stale run 40 periods at 1 kHz,
test_timing_faults.py). For a run with a longer one, what a stall cannot break is that the
nodes do what the law does in-process under the same timing: `replay` runs the same scenario
through core/sim/loop.py on the run's own stale steps (a trace: the answer to state k - d held
over each step the recorded effort changed, the plant keeping its torque over every other).
"""
from __future__ import annotations

import math

import numpy as np

from tvsl_control.core.control.delay import HoldLength
from tvsl_control.core.params.tables import PLANT_PARAMS, build_law, build_plant, defaults
from tvsl_control.core.sim import timing_trace as tt
from tvsl_control.core.sim.loop import simulate
from tvsl_control.core.sim.scenario import controller_model

#: the longest stale run of the recorded loaded-host traces [s] (40 periods at T = 1 ms)
TRACED_STALE = 0.040


def stale_steps(effort) -> np.ndarray:
    """(N,) bool per step k of a run whose state k's effort is `effort[k]` (the torque held
    over step k - 1, arm_sim's joint_states.effort): True where step k held the torque of the
    step before (nothing new took effect). Step 0 and the braked steps before the first
    command are not stale."""
    e = np.asarray(effort, dtype=float)
    held = e[1:]  # held[k]: over step k
    out = np.zeros(len(held), dtype=bool)
    out[1:] = np.all(held[1:] == held[:-1], axis=1) & np.any(held[1:] != 0.0, axis=1)
    return out


def longest_stale(effort, period: float) -> float:
    """The longest run of stale steps [s] (see `stale_steps`)."""
    best = run = 0
    for s in stale_steps(effort).tolist():
        run = run + 1 if s else 0
        best = max(best, run)
    return best * period


def trace_of(effort, delay: int) -> tt.TimingTrace:
    """The run's timing as a trace: the answer to state k - `delay` takes effect at each step
    k that is not stale, the plant keeps its torque over the stale ones (brakes over the steps
    with zero effort before the first command) (the states whose
    answer never took effect count as unanswered: keep-last 1 answers the newest after a
    stall)."""
    stale = stale_steps(effort)
    n = len(stale)
    braked = ~np.any(np.asarray(effort, dtype=float)[1:] != 0.0, axis=1)
    effect = np.full(n, -1, dtype=np.int64)
    for k in np.flatnonzero(~stale & ~braked).tolist():
        if k >= delay:
            effect[k - delay] = k
    answered = effect >= 0
    answered[n - delay:] = True  # the last states' answers fall past the run
    return tt.from_effect_steps(effect, answered, 'the run\'s stale steps')


def replay(sc, effort, delay: int, period: float):
    """The scenario `sc` (its plant and controller sections as the nodes ran them) in-process
    on the run's stale steps, as many steps as `effort` has states: core/sim/loop.py's
    SimResult."""
    setup = build_plant(sc.plant)
    model = controller_model(sc.controller)
    names = setup.model.joint_names
    q_start = setup.q0[[names.index(j) for j in model.joint_names]]
    law = build_law(sc.controller, model=model, q_start=q_start)
    duration = (len(effort) - 1) * period
    return simulate(setup.model, law, sample_time=period, duration=duration, q0=setup.q0,
                    dq0=setup.dq0, disturbance=setup.disturbance,
                    substeps=int(sc.plant.get('substeps', defaults(PLANT_PARAMS)['substeps'])),
                    effort_limits=setup.effort_limits, command_timing=trace_of(effort, delay),
                    commanded=setup.commanded, applied_effort=True)


def recovering(effort, period: float, forget: float | None = None) -> np.ndarray:
    """(N,) bool per step: within a stale run longer than `TRACED_STALE`, or in the law's
    recovery after it -- the periods its hold length (core/control/delay.py HoldLength, forgot
    by `forget` per period, its default when None) takes to come back from the run's length L
    to within 5 % of one period, ceil(ln(0.05 / (L - 1)) / ln(forget)). Over a hold of L
    periods the law steers onto its line over L periods, then ever faster as L is forgotten:
    the correction of what the arm drifted under the held torque is made there."""
    if forget is None:
        forget = HoldLength(period).forget
    stale = stale_steps(effort)
    out = np.zeros(len(stale), dtype=bool)
    longest = int(round(TRACED_STALE / period))
    k, n = 0, len(stale)
    while k < n:
        if not stale[k]:
            k += 1
            continue
        j = k
        while j < n and stale[j]:
            j += 1
        length = j - k + 1  # periods one command was held (the fresh step before the run too)
        if length > longest:
            back = math.ceil(math.log(0.05 / (length - 1)) / math.log(forget))
            out[k:j + back] = True
        k = j
    return out


def stall_free_states(effort, period: float) -> int:
    """How many states of the run, from the first, come before its first stale run longer
    than `TRACED_STALE` (all of them: none): the part of the motion a stall has not touched
    (the state ending the last fresh step before the run is its last)."""
    stale = stale_steps(effort)
    longest = int(round(TRACED_STALE / period))
    run = 0
    for k, s in enumerate(stale.tolist()):
        run = run + 1 if s else 0
        if run + 1 > longest:  # the fresh step before the run held the command too
            return k - run + 2
    return len(effort)
