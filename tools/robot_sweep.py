"""robot_sweep: every arm URDF of example-robot-data through both nodes' model code (issue 25).

    python -m tools.robot_sweep [--write] [--check] [--duration S]

For each URDF of the installed example-robot-data package that has an arm (an arm, or the arm
of a mobile manipulator, a humanoid, a legged robot or a flying base, named in :data:`ARMS`),
two cases: the arm as ``joints`` (a plain arm: all joints but the last, which the controller
then locks and arm_sim holds), and all joints. Each is built as arm_sim builds its plant
(``build_plant``) and as smc_controller builds its law (``build_law``), then runs a short
lockstep motion in-process: the discrete TVSL (v_max from the URDF, a_max 1 rad/s^2, c_f 3 1/s,
effort limits from the URDF) from q(0) = 0 (clipped into the limits, as arm_sim's default),
each controlled joint 0.1 rad (or a quarter of its range) towards the inside of its limits,
through arm_sim's own plant (core/sim/plant.py, stepped by core/sim.simulate): the gripper hold
of the other joints, RK4 with 4 sub-steps, the end stops, the divergence check. What is
refused is refused with the message that names the cause, shown in the table.

``--write`` rewrites the table of docs/robots.md (between its markers), ``--check`` exits 1
when it differs from what this run gives (test/test_robot_sweep.py does the same).
"""
from __future__ import annotations

import argparse
import importlib.metadata as md
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tvsl_control.core.design import tvsl_lines
from tvsl_control.core.params.tables import build_law, build_plant
from tvsl_control.core.sim.plant import PlantDiverged
from tvsl_control.core.sim.loop import simulate
from tvsl_control.core.dynamics.urdf_arm import wrap_near

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'robots.md'
BEGIN, END = '<!-- robot-sweep:begin -->', '<!-- robot-sweep:end -->'
T = 0.002
#: The sweep's settings, as docs/robots.md states them (test_robot_sweep reads its words)
DURATION = 0.2       # s of lockstep motion per case
SUBSTEPS = 4         # RK4 sub-steps (arm_sim's default)
A_MAX = 1.0          # rad/s^2
C_F = 3.0            # 1/s
STEP = 0.1           # rad (m): each controlled joint's move towards the inside of its limits,
STEP_OF_RANGE = 0.25  # or this share of its range when that is less
ROBOTS = 'share/example-robot-data/robots/'


def _seq(fmt, a, b):
    return [fmt.format(i) for i in range(a, b + 1)]


# the left arms of the humanoids, each once for the URDF variants that share it
ROMEO_ARM = ['LShoulderPitch', 'LShoulderYaw', 'LElbowRoll', 'LElbowYaw', 'LWristRoll',
             'LWristYaw', 'LWristPitch']
ICUB_ARM = ['l_shoulder_pitch', 'l_shoulder_roll', 'l_shoulder_yaw', 'l_elbow',
            'l_wrist_prosup', 'l_wrist_pitch', 'l_wrist_yaw']
G1_ARM = [f'left_{j}_joint' for j in ('shoulder_pitch', 'shoulder_roll', 'shoulder_yaw',
                                      'elbow', 'wrist_roll', 'wrist_pitch', 'wrist_yaw')]
ALEX_ARM = ['LeftShoulderPitch', 'LeftShoulderRoll', 'LeftShoulderYaw', 'LeftElbowPitch',
            'LeftWristYaw', 'LeftWristRoll']
SIMPLE_HUMANOID_ARM = ['LARM_SHOULDER_P', 'LARM_SHOULDER_R', 'LARM_SHOULDER_Y', 'LARM_ELBOW',
                       'LARM_WRIST_Y', 'LARM_WRIST_P', 'LARM_WRIST_R']

#: URDF under robots/ -> (kind, the arm's joints; None: all but the last joint)
ARMS = {
    'ur_description/urdf/ur3.urdf': ('arm', None),
    'ur_description/urdf/ur3_gripper.urdf': ('arm', None),
    'ur_description/urdf/ur3_joint_limited_robot.urdf': ('arm', None),
    'ur_description/urdf/ur3_robot.urdf': ('arm', None),
    'ur_description/urdf/ur5_gripper.urdf': ('arm', None),
    'ur_description/urdf/ur5_joint_limited_robot.urdf': ('arm', None),
    'ur_description/urdf/ur5_robot.urdf': ('arm', None),
    'ur_description/urdf/ur10_joint_limited_robot.urdf': ('arm', None),
    'ur_description/urdf/ur10_robot.urdf': ('arm', None),
    'panda_description/urdf/panda.urdf': ('arm', _seq('panda_joint{}', 1, 7)),
    'panda_description/urdf/panda_collision.urdf': ('arm', _seq('panda_joint{}', 1, 7)),
    'kinova_description/robots/kinova.urdf': ('arm', None),
    'z1_description/urdf/z1.urdf': ('arm', None),
    'so_arm_description/urdf/so100.urdf': ('arm', None),
    'so_arm_description/urdf/so101.urdf': ('arm', None),
    'xarm_description/urdf/xarm7.urdf': ('arm', None),
    'talos_data/robots/talos_left_arm.urdf': ('arm', None),
    'double_pendulum_description/urdf/double_pendulum.urdf': ('arm', None),
    'double_pendulum_description/urdf/double_pendulum_continuous.urdf': ('arm', None),
    'double_pendulum_description/urdf/double_pendulum_simple.urdf': ('arm', None),
    'asr_twodof_description/urdf/TwoDofs.urdf': ('arm', None),
    'finger_edu_description/robots/finger_edu.urdf': ('arm', None),
    'borinot_description/urdf/borinot_flying_arm_2.urdf': ('flying arm', None),
    'hextilt_description/urdf/hextilt_flying_arm_5.urdf': ('flying arm', None),
    'baxter_description/urdf/baxter.urdf': (
        'two-arm', ['left_s0', 'left_s1', 'left_e0', 'left_e1', 'left_w0', 'left_w1',
                    'left_w2']),
    'tiago_description/robots/tiago.urdf': ('mobile manipulator', _seq('arm_{}_joint', 1, 7)),
    'tiago_description/robots/tiago_no_hand.urdf': ('mobile manipulator',
                                                    _seq('arm_{}_joint', 1, 7)),
    'tiago_description/robots/tiago_dual.urdf': ('mobile manipulator',
                                                 _seq('arm_left_{}_joint', 1, 7)),
    'tiago_pro_description/robots/tiago_pro.urdf': ('mobile manipulator',
                                                     _seq('arm_left_{}_joint', 1, 7)),
    'pr2_description/urdf/pr2.urdf': (
        'mobile manipulator', ['l_shoulder_pan_joint', 'l_shoulder_lift_joint',
                               'l_upper_arm_roll_joint', 'l_elbow_flex_joint',
                               'l_forearm_roll_joint', 'l_wrist_flex_joint',
                               'l_wrist_roll_joint']),
    'centauro_description/urdf/centauro.urdf': ('legged manipulator',
                                                _seq('j_arm1_{}', 1, 6)),
    'b1_description/urdf/b1-z1.urdf': ('legged manipulator', _seq('joint{}', 1, 6)),
    'anymal_b_simple_description/robots/anymal-kinova.urdf': (
        'legged manipulator', _seq('j2s6s200_joint_{}', 1, 6)),
    'talos_data/robots/talos_full_v2.urdf': ('humanoid', _seq('arm_left_{}_joint', 1, 7)),
    'talos_data/robots/talos_full_v2_box.urdf': ('humanoid', _seq('arm_left_{}_joint', 1, 7)),
    'talos_data/robots/talos_reduced.urdf': ('humanoid', _seq('arm_left_{}_joint', 1, 7)),
    'talos_data/robots/talos_reduced_box.urdf': ('humanoid', _seq('arm_left_{}_joint', 1, 7)),
    'talos_data/robots/talos_reduced_corrected.urdf': ('humanoid',
                                                       _seq('arm_left_{}_joint', 1, 7)),
    'romeo_description/urdf/romeo.urdf': (
        'humanoid', ROMEO_ARM),
    'romeo_description/urdf/romeo_small.urdf': (
        'humanoid', ROMEO_ARM),
    'romeo_description/urdf/romeo_laas_small.urdf': (
        'humanoid', [f'{j}_joint' for j in ROMEO_ARM]),
    'icub_description/robots/icub.urdf': (
        'humanoid', ICUB_ARM),
    'icub_description/robots/icub_reduced.urdf': (
        'humanoid', ICUB_ARM),
    'g1_description/urdf/g1_29dof_rev_1_0.urdf': (
        'humanoid', G1_ARM),
    'g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf': (
        'humanoid', G1_ARM),
    'alex_description/urdf/alex_nub_hands.urdf': (
        'humanoid', ALEX_ARM),
    'alex_description/urdf/alex_psyonic_hands.urdf': (
        'humanoid', ALEX_ARM),
    'alex_description/urdf/alex_sake_hands.urdf': (
        'humanoid', ALEX_ARM),
    'human_description/robots/human.urdf': (
        'humanoid', ['left_shoulder_Z', 'left_shoulder_X', 'left_shoulder_Y', 'left_elbow_Z',
                     'left_elbow_Y', 'left_wrist_Z', 'left_wrist_X']),
    'simple_humanoid_description/urdf/simple_humanoid.urdf': (
        'humanoid', SIMPLE_HUMANOID_ARM),
    'simple_humanoid_description/urdf/simple_humanoid_classical.urdf': (
        'humanoid', SIMPLE_HUMANOID_ARM),
}


@dataclass(frozen=True)
class Outcome:
    """One case of the sweep: ``result`` 'ok', 'refused' (a ValueError naming the cause) or
    'diverged' (the plant's divergence check); ``detail`` the figures or the message."""

    urdf: str
    kind: str
    case: str          # 'arm' or 'all'
    n_model: int
    n_joints: int
    result: str
    detail: str


def urdf_files() -> list[str]:
    """Every URDF of the installed example-robot-data, as a path under robots/."""
    dist = md.distribution('example-robot-data')
    out = []
    for f in dist.files or ():
        s = str(f).replace('\\', '/')
        if s.endswith('.urdf') and ROBOTS in s:
            out.append(s.split(ROBOTS, 1)[1])
    return sorted(out)


def _robots_dir() -> str:
    """The installed package's robots/ directory, with a trailing slash."""
    from tvsl_control.core.dynamics.urdf_arm import example_robot_data_path
    p = example_robot_data_path('ur_description/urdf/ur5_robot.urdf')
    return p[:p.index('ur_description/urdf/ur5_robot.urdf')]


def _targets(lo, hi, q0):
    """q0 moved STEP (or STEP_OF_RANGE of the range) towards the inside of [lo, hi]."""
    span = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
    d = np.minimum(STEP, STEP_OF_RANGE * span)
    up = (hi - q0) >= (q0 - lo)
    return np.where(up, q0 + d, q0 - d)


def run_case(urdf: str, joints, duration: float) -> tuple[int, int, str]:
    """(joints of the model, controlled joints, figures) of one case; raises ValueError
    (ParameterError, ModelError, DesignError) with the refusal."""
    spec = 'example-robot-data/' + urdf
    plant = build_plant({'model': spec, 'joints': list(joints), 'sample_time': T})
    m = plant.model
    idx = np.array(plant.commanded, dtype=int)
    names = [m.joint_names[i] for i in idx]
    q = np.clip(np.zeros(m.n), m.position_lower, m.position_upper)
    why = m.singular_at(q)  # arm_sim's start-up check
    if why is not None:
        raise ValueError(f'initial_positions (0 within the limits): {why}')
    target = _targets(m.position_lower[idx], m.position_upper[idx], q[idx])
    law = build_law({'model': spec, 'joints': names, 'sample_time': T, 'law': 'tvsl_discrete',
                     'target_positions': target.tolist(), 'tvsl.v_max': [],
                     'tvsl.a_max': [A_MAX], 'tvsl.c_f': [C_F]}, q_start=q[idx])
    # the in-process loop on arm_sim's own plant (core/sim/plant.py: the joints outside `joints`
    # held, end stops, divergence) with the law shown the state as smc_controller shows it
    try:
        r = simulate(m, law, sample_time=T, duration=duration, q0=q, dq0=np.zeros(m.n),
                     substeps=SUBSTEPS, effort_limits=plant.effort_limits,
                     commanded=plant.commanded, applied_effort=False)
    except PlantDiverged as exc:
        raise ValueError(f'simulation diverged: {exc}') from None
    designs = law.designs
    saturated = r.saturated[:-1].any(axis=0)  # the answers held over the steps of the run
    stopped = r.stop_steps > 0
    cont = m.continuous[idx]
    qs = r.q
    t = r.t
    e = wrap_near(qs, np.broadcast_to(target, qs.shape), np.broadcast_to(cont, qs.shape)) - target
    itae = np.trapezoid(t[:, None] * np.abs(e), t, axis=0)
    want = np.array([tvsl_lines.itae(d.A, d.e0, C_F, t[-1]) if math.isfinite(d.A) and d.A > 0
                     else np.nan for d in designs])
    ratio = itae / want
    fig = f'ITAE / eq. (12) {np.nanmin(ratio):.4f}-{np.nanmax(ratio):.4f}'
    if saturated.any():
        fig += '; torque saturated on ' + ', '.join(n for n, s in zip(names, saturated) if s)
    if stopped.any():
        k = int(stopped.sum())
        fig += f'; {k} joint{"s" if k > 1 else ""} on an end stop'
    return m.n, idx.size, fig


def sweep(duration: float = DURATION) -> list[Outcome]:
    """Every case of :data:`ARMS` (module docstring)."""
    out = []
    for urdf in sorted(ARMS):
        kind, arm = ARMS[urdf]
        for case in ('arm', 'all'):
            try:
                if case == 'arm' and arm is None:
                    from tvsl_control.core.dynamics.load import load_model
                    joints = list(load_model('example-robot-data/' + urdf).joint_names[:-1])
                else:
                    joints = [] if case == 'all' else arm
                n_model, n_joints, fig = run_case(urdf, joints, duration)
                out.append(Outcome(urdf, kind, case, n_model, n_joints, 'ok', fig))
            except ValueError as exc:
                # the package's own directory named as the table does (machine-independent)
                msg = ' '.join(str(exc).split()).replace(_robots_dir(), '')
                result = 'diverged' if msg.startswith('simulation diverged') else 'refused'
                out.append(Outcome(urdf, kind, case, 0, 0, result, msg))
    return out


def table(outcomes, files=None) -> str:
    """The markdown table of docs/robots.md, and the URDFs the sweep leaves out."""
    lines = ['| URDF (under robots/) | kind | case | joints | result |', '|---|---|---|---|---|']
    for o in outcomes:
        joints = '-' if o.result != 'ok' else f'{o.n_joints} of {o.n_model}'
        detail = o.detail.replace('|', '\\|')
        lines.append(f'| `{o.urdf}` | {o.kind} | {o.case} | {joints} | {o.result}: {detail} |')
    files = urdf_files() if files is None else files
    rest = [f for f in files if f not in ARMS]
    lines += ['', f'Not swept (no arm: legged robots, hands, quadrotors), {len(rest)} files: '
              + ', '.join(f'`{f}`' for f in rest) + '.']
    return '\n'.join(lines)


def _section(text: str) -> str:
    return text[text.index(BEGIN) + len(BEGIN):text.index(END)].strip('\n')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='robot_sweep', description=__doc__.split('\n')[0])
    ap.add_argument('--write', action='store_true', help=f'rewrite the table in {DOC.name}')
    ap.add_argument('--check', action='store_true', help='exit 1 if the table differs')
    ap.add_argument('--duration', type=float, default=DURATION, help='motion per case [s]')
    args = ap.parse_args(argv)
    text = table(sweep(args.duration))
    print(text)
    if args.write:
        doc = DOC.read_text()
        a, b = doc.index(BEGIN) + len(BEGIN), doc.index(END)
        DOC.write_text(doc[:a] + '\n' + text + '\n' + doc[b:])
    if args.check and _section(DOC.read_text()) != text:
        print(f'robot_sweep: {DOC} differs from this run', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
