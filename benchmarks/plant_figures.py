"""arm_sim's plant step on URDF models of 2 to 48 joints, beside Pinocchio's own ABA (issue 25).

The step is the node's own: an :class:`~tvsl_control.nodes.arm_sim.ArmSim` made in this
process (rclpy, no subscriber), its ``_advance`` called with one whole-period piece -- the
gripper hold of the joints not in ``joints`` (one RNEA), RK4 with ``substeps`` sub-steps (4 ABA
calls each), divergence check, end stops, the JointState publish. The baseline is one
``pin.aba`` call on the same model and state, timed in the same run, so the ratio step / ABA
is what the numbers mean on a loaded machine. The lockstep rows run TIAGo through arm_sim and
smc_controller (two processes, and composed in one; DDS on loopback) at 4 and 1 sub-steps and
read arm_sim's real-time factor (the median of LOCKSTEP_RUNS runs of each, taken in turn), beside the DDS round trip with no work and the integration
error of fewer sub-steps.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml

from .dds_lockstep import pingpong
from .harness import Result, Row, figure

T = 0.002
LOCKSTEP_RUNS = 3  # runs of each lockstep row: the median, and the slowest in the p99 column
ERD = 'example-robot-data/'
TIAGO = ERD + 'tiago_description/robots/tiago.urdf'
TIAGO_ARM = [f'arm_{i}_joint' for i in range(1, 8)]
TIAGO_Q0 = [0.0, 0.2, 0.0, -1.5, 1.0] + [0.0] * 43
#: (label, model, joints: [] for all, q(0): None for 0 clipped to the limits)
MODELS = (
    ('planar_2dof', 'planar_2dof', [], None),
    ('UR5', ERD + 'ur_description/urdf/ur5_robot.urdf', [], None),
    ('Panda', ERD + 'panda_description/urdf/panda.urdf', [f'panda_joint{i}' for i in range(1, 8)],
     None),
    ('Baxter', ERD + 'baxter_description/urdf/baxter.urdf',
     ['left_s0', 'left_s1', 'left_e0', 'left_e1', 'left_w0', 'left_w1', 'left_w2'],
     [0.0] + [0.0, -0.8, 0.0, 1.8, 0.0, 0.5, 0.0, 0.0, 0.0] * 2),
    ('TIAGo', TIAGO, TIAGO_ARM, TIAGO_Q0),
)


def _node_step(spec, joints, q0, substeps, samples):
    """(step times, ABA times, n) [s] of arm_sim's `_advance` and of one pin.aba, alternating."""
    import pinocchio as pin
    import rclpy
    from rclpy.parameter import Parameter

    from tvsl_control.nodes.arm_sim import ArmSim

    from tvsl_control.core.dynamics.load import load_model
    if q0 is None:
        m = load_model(spec)
        q0 = np.clip(np.zeros(m.n), m.position_lower, m.position_upper).tolist()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = ArmSim(context=ctx, parameter_overrides=[
            Parameter('model', value=spec), Parameter('joints', value=list(joints)),
            Parameter('lockstep', value=True), Parameter('substeps', value=substeps),
            Parameter('initial_positions', value=[float(x) for x in q0])])
        node.get_logger().set_level(30)  # WARN: the end stops' first-contact lines are INFO
        plant = node.plant
        model = plant.model
        data = model.create_data()
        # the arm's gravity held from its start (so it stays where it is, as under control)
        u = model.gravity(plant.q)[plant.commanded]
        q, v, tau = plant.q.copy(), plant.dq.copy(), np.zeros(model.n)
        pm, aba_fn, command, advance = model.pin_model, pin.aba, plant.command, node._advance
        clock = time.perf_counter_ns
        steps, aba = np.empty(samples), np.empty(samples)
        for i in range(-20, samples):  # alternating: both see the machine's load of the moment
            t0 = clock()
            command(u)  # what lockstep's command callback does before the step
            advance()
            t1 = clock()
            aba_fn(pm, data, q, v, tau)
            t2 = clock()
            if i >= 0:
                steps[i], aba[i] = (t1 - t0) * 1e-9, (t2 - t1) * 1e-9
        n = model.n
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    return steps, aba, n


def _decode_times(spec: str, samples: int):
    """Per-call seconds of wire.joint_state.decode on a state of the model's joints, with the
    nodes' NameCache and without, alternating call by call."""
    from tvsl_control.core.dynamics.load import load_model
    from tvsl_control.wire import joint_state as js
    names = load_model(spec).joint_names
    n = len(names)
    raw = js.encode(123_456_789, names, np.linspace(-1, 1, n), np.zeros(n), np.ones(n))
    cache, clock = js.NameCache(), time.perf_counter_ns
    cached, plain = np.empty(samples), np.empty(samples)
    for i in range(-20, samples):
        t0 = clock()
        js.decode(raw, names=cache)
        t1 = clock()
        js.decode(raw)
        t2 = clock()
        if i >= 0:
            cached[i], plain[i] = (t1 - t0) * 1e-9, (t2 - t1) * 1e-9
    return cached, plain


def _lockstep_tiago(workdir: Path, duration: float, substeps: int, composed: bool) -> dict:
    """TIAGo's raw URDF, its arm as `joints`, in lockstep: arm_sim and smc_controller as two
    processes, or `composed` (both nodes in one process, nodes/compose.py --no-recorder)."""
    from .dds_common import (CONTROLLER_READY, Proc, _node, _wait_for_text, domain_id,
                             node_env, sim_summary)
    workdir.mkdir(parents=True, exist_ok=True)
    common = {'model': TIAGO, 'sample_time': T}
    params = workdir / f'tiago_{substeps}_{int(composed)}.yaml'
    params.write_text(yaml.safe_dump({
        'arm_sim': {'ros__parameters': {**common, 'joints': list(TIAGO_ARM),
                                        'initial_positions': list(TIAGO_Q0), 'lockstep': True,
                                        'publish_clock': True, 'duration': duration,
                                        'substeps': substeps}},
        'smc_controller': {'ros__parameters': {
            **common, 'joints': list(TIAGO_ARM), 'use_sim_time': True, 'law': 'tvsl_discrete',
            'target_positions': [0.5, -0.3, -1.2, 1.3, 0.3, -0.3, 0.3],
            'tvsl': {'v_max': [], 'a_max': [1.0], 'c_f': [3.0]}}}}))
    env = node_env(domain_id(), True)
    procs = {}
    try:
        if composed:
            procs['sim'] = Proc(['-m', 'tvsl_control.nodes.compose', '--no-recorder',
                                 '--ros-args', '--params-file', str(params)], env,
                                workdir / f'composed_{substeps}.log')
        else:
            procs['controller'] = _node('smc_controller', '--params-file', str(params),
                                        env=env, log=workdir / 'controller.log')
            _wait_for_text(procs['controller'], [CONTROLLER_READY], 60.0,
                           'the controller did not start')
            procs['sim'] = _node('arm_sim', '--params-file', str(params), env=env,
                                 log=workdir / f'sim_{substeps}.log')
        rc = procs['sim'].wait(120.0 + 20 * duration)
        text = procs['sim'].text()
        if rc != 0:
            raise RuntimeError(f'arm_sim exited with {rc}:\n{text[-2000:]}')
    finally:
        for p in procs.values():
            p.stop()
    return sim_summary(text)


def _substep_error(samples: int) -> dict:
    """{substeps: max |q - q(16 sub-steps)|} [rad] over the arm's joints: TIAGo's plant in
    closed loop (a w = 10 rad/s computed-torque hold of the arm about a moving set-point, the
    rest held as arm_sim holds it), the same run at 1, 2, 4 and 16 RK4 sub-steps."""
    from tvsl_control.core.dynamics.load import load_model
    from tvsl_control.core.dynamics.position_hold import hold_torque
    from tvsl_control.core.sim.plant import Plant
    model = load_model(TIAGO)
    idx = [model.joint_names.index(j) for j in TIAGO_ARM]
    q0 = np.clip(np.array(TIAGO_Q0), model.position_lower, model.position_upper)
    phase = np.arange(len(idx))
    runs = {}
    for sub in (1, 2, 4, 16):
        plant = Plant(model, T, q0, commanded=idx, substeps=sub)
        qs = np.empty((samples, len(idx)))
        for k in range(samples):
            ref = q0.copy()
            ref[idx] += 0.3 * np.sin(np.pi * k * T + phase)
            plant.command(hold_torque(model, None, plant.q, plant.dq, ref, 10.0)[idx])
            plant.advance()
            qs[k] = plant.q[idx]
        runs[sub] = qs
    return {sub: float(np.abs(runs[sub] - runs[16]).max()) for sub in (1, 2, 4)}


@figure('urdf_plant', title="arm_sim's plant step on URDF models of 2-48 joints beside "
        "Pinocchio's ABA, T = 2 ms", order=25)
def urdf_plant(ctx) -> Result:
    samples = 300 if ctx.quick else 2000
    rows, ratios = [], {}
    for label, spec, joints, q0 in MODELS:
        steps, aba, n = _node_step(spec, joints, q0, 4, samples)
        st, ab = float(np.median(steps)), float(np.median(aba))
        ratios[label] = (n, float(np.median(steps / aba)), st, ab)
        rows.append(Row('urdf_plant', f'{label} ({n} joints): arm_sim step, 4 sub-steps',
                        st * 1e6, float(np.percentile(steps, 99)) * 1e6, 'us',
                        'pin.aba, one call', ab * 1e6, float(np.percentile(aba, 99)) * 1e6,
                        '-', None, samples, note=f'step / ABA = {ratios[label][1]:.1f}'))
    for sub in (1, 2):
        steps, aba, n = _node_step(TIAGO, TIAGO_ARM, TIAGO_Q0, sub, samples)
        st, ab = float(np.median(steps)), float(np.median(aba))
        rows.append(Row('urdf_plant', f'TIAGo (48 joints): arm_sim step, {sub} sub-step(s)',
                        st * 1e6, float(np.percentile(steps, 99)) * 1e6, 'us',
                        'pin.aba, one call', ab * 1e6, float(np.percentile(aba, 99)) * 1e6,
                        '-', None, samples,
                        note=f'step / ABA = {float(np.median(steps / aba)):.1f}'))
    cached, plain = _decode_times(TIAGO, samples)
    rows.append(Row('urdf_plant', "TIAGo's JointState (48 joints) taken by the controller: "
                    'decode, names cached (the nodes)', float(np.median(cached)) * 1e6,
                    float(np.percentile(cached, 99)) * 1e6, 'us',
                    'every name decoded again', float(np.median(plain)) * 1e6,
                    float(np.percentile(plain, 99)) * 1e6, '-', None, samples))
    duration = 1.0 if ctx.quick else 3.0
    lockstep = {}
    configs = ((4, False), (4, True), (1, False), (1, True))
    runs = {c: [] for c in configs}
    for _ in range(1 if ctx.quick else LOCKSTEP_RUNS):  # in turn: each sees the host's moments
        for sub, composed in configs:
            lk = _lockstep_tiago(Path(ctx.tmpdir) / 'tiago', duration, sub, composed)
            runs[sub, composed].append(lk['rtf'])
    for sub, composed in configs:
        got = runs[sub, composed]
        rtf = lockstep[sub, composed] = float(np.median(got))
        layout = 'arm_sim + smc_controller in one process (compose)' if composed else \
            'arm_sim + smc_controller, 2 processes'
        default = ' (the default)' if sub == 4 else ''
        rows.append(Row('urdf_plant', f'TIAGo lockstep, {layout}, {duration:g} s, '
                        f'{sub} sub-step(s){default}', rtf, min(got), 'x',
                        target='>= 5x', met=rtf >= 5.0, samples=len(got),
                        note=f'runs: {", ".join(f"{r:.2f}" for r in got)}'))
    error = _substep_error(1500)
    floor = pingpong(Path(ctx.tmpdir) / 'tiago', 300 if ctx.quick else 2000)
    table = '\n'.join(f'| {k} | {n} | {st * 1e6:.0f} | {ab * 1e6:.1f} | {r:.1f} |'
                      for k, (n, r, st, ab) in ratios.items())
    big, small = ratios['TIAGo'], ratios['UR5']
    growth = (big[2] / small[2]) / (big[3] / small[3])
    details = f"""
Method: arm_sim's own step (`ArmSim._advance`, one whole-period piece holding the arm's
gravity torque from its start) in this process, {samples} calls, beside {samples} calls of
`pin.aba` on the same model and state, alternating call by call (both see the same load);
medians, and the median of the per-call ratios. A step at 4 sub-steps is
16 ABA calls (RK4), one RNEA (the hold of the joints not in `joints`) and the numpy around
them; from 10 joints on the RK4's vector arithmetic is numpy's (`integrate.VECTOR_FROM`), below
per joint on Python floats, the same bits either way.

| model | joints | step [us] | ABA [us] | step / ABA |
|---|---|---|---|---|
{table}

From UR5 to TIAGo the step grew {big[2] / small[2]:.1f}x and ABA {big[3] / small[3]:.1f}x
(growth of the step relative to ABA's: {growth:.2f}; the step / ABA ratio
{small[1]:.1f} -> {big[1]:.1f}).

Where a TIAGo step goes: at 4 sub-steps the step is RK4's 16 ABA calls and the numpy around
them; the 16 calls alone are 16 x {big[3] * 1e6:.1f} us = {16 * big[3] * 1e6:.0f} us, {16 * big[3] / big[2] * 100:.0f} % of
the step ({big[2] * 1e6:.0f} us): Pinocchio's ABA, not the Python around it, is most of the
plant's cost. A real-time factor of 5 at T = 2 ms leaves 400 us for the whole lockstep round
trip: the plant, the controller's step and the two deliveries between the nodes; the DDS
round trip alone, with no work (JointState -> Float64MultiArray ping-pong, this run), is
{floor['two processes']['median_us']:.0f} us between two processes and
{floor['one process']['median_us']:.0f} us inside one.
Lockstep ({duration:g} s, the arm as `joints`, TVSL discrete): real-time factor
{lockstep[4, False]:.2f} in two processes and {lockstep[4, True]:.2f} composed at the default 4 sub-steps;
{lockstep[1, False]:.2f} and {lockstep[1, True]:.2f} at `substeps: 1` (medians of
{len(runs[1, True])} runs of each, taken in turn; composed at 1 sub-step:
{', '.join(f'{r:.2f}' for r in runs[1, True])}). The controller takes
the state's 48 names from the last state's when their bytes are the same
(`wire.joint_state.NameCache`): a decode takes {np.median(cached) * 1e6:.1f} us against
{np.median(plain) * 1e6:.1f} us decoding every name again.

What `substeps: 1` costs: RK4 at h = 2 ms on this arm in closed loop (a w = 10 rad/s hold of
the arm about a moving set-point, 3 s, the gripper and head held) is within
{error[1]:.1e} rad of 16 sub-steps ({error[2]:.1e} rad at 2, {error[4]:.1e} rad at 4),
far below anything the report resolves: for a big model `substeps: 1` and one process
(`tvsl_demo --compose`, or a component container) are the settings for speed.
"""
    return Result(rows, details)
