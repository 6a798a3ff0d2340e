"""Every user-facing parameter of arm_sim and smc_controller, and how they build the core objects.

One table per node (`PLANT_PARAMS`, `CONTROLLER_PARAMS`): name, default, unit, range, whether a
live change is safe, and a description. The nodes declare their ROS parameters from these
tables, the README's parameter reference is generated from them, and `build_plant` /
`build_law` turn a flat ``{name: value}`` dict into core objects -- the same code for the
in-process simulation, the nodes' start-up and their on-set validation (build a candidate,
keep the running one if it raises).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..sim.command_timing import TIMINGS
from ..design.dsmc_band import DesignError, sample_time_bound
from ..sim.disturbance import Disturbance
from ..control.hold import STOP_ACTIONS
from ..control.dsmc import DsmcLaw
from ..control.law import per_joint
from ..dynamics.errors import ModelError
from ..dynamics.friction import Friction
from ..dynamics.interface import ControllerModel
from ..dynamics.load import load_model
from ..dynamics.model import ModelScale
from ..dynamics.joint_view import JointView, joint_limits, resolve_joints
from ..control.reference import SetPoint, Sinusoid
from ..control.delay import DelayCompensated, check_delay
from ..control.tvsl import FORMS, TvslLaw
from ..control.tvsl_discrete import DiscreteTvslLaw
from .spec import (RECORDER_PARAMS, SCHEDULING_PARAMS, Param,  # noqa: F401 -- re-exported
                         ParameterError, _p, check_bounds, defaults)

LAW_NAMES = ('tvsl', 'tvsl_discrete', 'dlsmc', 'dtsmc')
#: Parameter groups that only some laws read (prefix -> those laws).
LAW_GROUPS = {'tvsl.': ('tvsl', 'tvsl_discrete'), 'dsmc.': ('dlsmc', 'dtsmc')}


PLANT_PARAMS = (
    _p('model', 'planar_2dof', 'string', '-', "arm: 'planar_2dof' (paper 000 eq. 24), "
       "'scara_3dof' (paper 001 eq. 48-49, consistent form) or a URDF path", live=False),
    _p('sample_time', 0.002, 'double', 's', 'T: period of joint_states and of the held command',
       live=False, low=1e-5, high=1.0),
    _p('initial_positions', [], 'double[]', 'rad | m', 'q(0); empty: zeros', live=False),
    _p('initial_velocities', [], 'double[]', 'rad/s | m/s', 'dq(0); empty: rest', live=False),
    _p('disturbance.amplitude', [], 'double[]', 'N m | N', 'A_i of d_i(t) = A_i cos(w_i t + phi_i)'),
    _p('disturbance.frequency', [], 'double[]', 'rad/s', 'w_i of the disturbance'),
    _p('disturbance.phase', [], 'double[]', 'rad', 'phi_i of the disturbance'),
    _p('friction.viscous', [], 'double[]', 'N m s/rad', "F^v; empty: the model's own (eq. 49 for "
       'scara_3dof, none for planar_2dof)', low=0.0),
    _p('friction.coulomb', [], 'double[]', 'N m', "F^d; empty: the model's own", low=0.0),
    _p('effort_limits', [], 'double[]', 'N m | N', "torques saturate at +-limit (per model "
       "joint); empty: the URDF's <limit effort> (none where it is absent or 0)", low=0.0,
       low_open=True),
    _p('lockstep', False, 'bool', '-', 'after publishing state k, wait for its command before '
       'integrating to k+1 (deterministic, faster than real time)', live=False),
    _p('publish_clock', False, 'bool', '-', 'publish simulation time on clock', live=False),
    _p('wait_for_subscribers', 1, 'int', '-', 'lockstep: publish the first state once '
       'joint_states has this many subscribers (e.g. 2: controller and recorder), and clock too '
       'with publish_clock (for 1 s at most)', live=False, low=0, high=100),
    _p('duration', 0.0, 'double', 's', 'stop after this much simulated time; 0: run until '
       'shut down', live=False, low=0.0),
    _p('substeps', 4, 'int', '-', 'integrator sub-steps per sample period', live=False, low=1,
       high=1000),
    _p('command_timeout', 50, 'int', 'periods', 'no command for this many periods (real time) '
       'applies the timeout_action torque until commands return', low=1, high=1000000),
    _p('timeout_action', 'zero', 'string', '-', "torque after command_timeout: 'zero' (torque "
       "off: an arm under gravity falls) or 'hold' (C dq + G - D (2 w dq + w^2 (q - q_hold)), "
       'w = 20 rad/s: the position where the timeout began held, critically damped, within '
       'effort_limits)', choices=('zero', 'hold')),
    _p('command_delay', 0, 'int', 'periods', 'd: the command answering state k is held over '
       '[t_k+d, t_k+d+1] (lockstep; real time: d periods on top of command_timing); brakes '
       'until the first command takes effect', live=False, low=0, high=10000),
    _p('command_timing', 'arrival', 'string', '-', "real time: when a command takes effect: "
       "'arrival' (when it arrives, the step integrated in pieces; after the period: from the "
       "next one's start), 'next_period' (at the next period boundary, as ros2_control's "
       "read-update-write), 'sample' (held over the whole period it arrived in: the ideal "
       'loop)', live=False, choices=TIMINGS),
    _p('joints', [], 'string[]', '-', "the joints that take commands, in the order of the "
       "command's data; the model's others are held where they start (a stiff critically damped "
       "hold, w = 50 rad/s, as a gripper's own controller would); empty: all, the model's order",
       live=False),
) + SCHEDULING_PARAMS

CONTROLLER_PARAMS = (
    _p('law', 'tvsl', 'string', '-', "'tvsl' (paper 000 law as printed), 'tvsl_discrete', "
       "'dlsmc', 'dtsmc'", live=False, choices=LAW_NAMES),
    _p('model', 'planar_2dof', 'string', '-', "the controller's nominal model (as arm_sim's "
       'model)', live=False),
    _p('model_scale.inertia', 1.0, 'double', '-', 'D^ = factor * D (paper 001: 0.95)', low=0.0),
    _p('model_scale.coriolis', 1.0, 'double', '-', 'C^ = factor * C (paper 001: 0.8)', low=0.0),
    _p('model_scale.gravity', 1.0, 'double', '-', 'G^ = factor * G (paper 001: 0.9)', low=0.0),
    _p('model_scale.friction', 1.0, 'double', '-', 'F^ = factor * F (paper 001: 0.95)', low=0.0),
    _p('friction.viscous', [], 'double[]', 'N m s/rad', "nominal F^v; empty: the model's own",
       low=0.0),
    _p('friction.coulomb', [], 'double[]', 'N m', "nominal F^d; empty: the model's own", low=0.0),
    _p('joints', [], 'string[]', '-', "joint names, in the order of the command's data and of "
       "every per-joint value; a subset of the model's: the others are locked where measured; "
       "empty: all, the model's order", live=False),
    _p('sample_time', 0.002, 'double', 's', 'T the laws are designed for (must match arm_sim)',
       live=False, low=1e-5, high=1.0),
    _p('target_positions', [], 'double[]', 'rad | m', 'q_d of a set-point motion; setting it '
       'starts a new motion from the current state; empty: hold the first state received'),
    _p('reference.type', 'setpoint', 'string', '-', "'setpoint' (target_positions) or "
       "'sinusoid' (q_d = offset + amplitude sin(frequency t + phase))",
       choices=('setpoint', 'sinusoid')),
    _p('reference.offset', [0.0], 'double[]', 'rad | m', 'sinusoid offset'),
    _p('reference.amplitude', [0.0], 'double[]', 'rad | m', 'sinusoid amplitude'),
    _p('reference.frequency', [0.0], 'double[]', 'rad/s', 'sinusoid frequency'),
    _p('reference.phase', [0.0], 'double[]', 'rad', 'sinusoid phase'),
    _p('tvsl.v_max', [2.0], 'double[]', 'rad/s', "velocity limit v_i max (eq. 13); empty: the "
       "URDF's <limit velocity>", low=0.0, low_open=True),
    _p('tvsl.a_max', [4.0], 'double[]', 'rad/s^2', 'acceleration limit a_i max (eq. 18)', low=0.0,
       low_open=True),
    _p('tvsl.c_f', [1.0], 'double[]', '1/s', 'final slope c_fi of the line (eq. 4)', low=0.0,
       low_open=True),
    _p('tvsl.gamma', [0.0], 'double[]', 'N m', 'switching gain of law (5), >= d_i max', low=0.0),
    _p('tvsl.zeta', [0.0], 'double[]', 'rad/s^2', 'switching gain of law (6)', low=0.0),
    _p('tvsl.form', 'inertia', 'string', '-', "'inertia' = law (5), 'identity' = law (6)",
       choices=FORMS),
    _p('tvsl.boundary', [0.0], 'double[]', 'rad/s', 'boundary layer delta_i (eq. 47); 0 = sign',
       low=0.0),
    _p('tvsl.torque_feasible', True, 'bool', '-', 'scale the rotation rates down so that the '
       "designed motion's torque (RNEA along eqs. 7-10, nominal model) stays within "
       'effort_limits (branch torque); no effect without effort limits'),
    _p('dsmc.lambda', [3.0], 'double[]', '1/s', 'surface slope lambda_i (eqs. 7, 38)', low=0.0,
       low_open=True),
    _p('dsmc.h', [2.0], 'double[]', '1/s', 'reaching rate h_i (eq. 15), 1 - h T > 0', low=0.0,
       low_open=True),
    _p('dsmc.p', 0.6, 'double', '-', 'terminal power p1/p2, odd integers (eq. 38)', low=0.0,
       high=1.0, low_open=True, high_open=True),
    _p('dsmc.delta_a', [5.0], 'double[]', 'rad/s^2', 'delta_A of eq. (31) per joint', low=0.0),
    _p('dsmc.delta_d', [], 'double[]', '-', 'delta_D of eq. (31), n*n row-major; empty: identity',
       low=0.0),
    _p('dsmc.boundary', [0.0], 'double[]', 'rad/s', 'boundary layer delta_i (eq. 47); 0 = sign',
       low=0.0),
    _p('dsmc.band_max', [], 'double[]', 'rad/s', 'required bound Delta_i max on |s_i| (Remark 4); '
       'if set, T must stay below T_max of eq. (34); empty: not checked', low=0.0,
       low_open=True),
    _p('effort_limits', [], 'double[]', 'N m | N', "the controller's torque limits (saturated and "
       "counted); empty: the URDF's <limit effort> (none where it is absent or 0)", low=0.0,
       low_open=True),
    _p('command_delay', 0, 'int', 'periods', 'd: the command answering state k takes effect '
       'at t_k + d T (1 behind a ros2_control robot: read -> update -> write); every law '
       'answers the state it predicts for that time (core/control/delay.py)', live=False, low=0,
       high=1000),
    _p('tvsl.steer_rate', 0.0, 'double', '1/s', "tvsl_discrete: s is steered back to the moving "
       "line as s(k+1) = exp(-steer_rate T) s(k); larger = faster, less robust to an inertia "
       'error and the delay; 0: chosen for command_delay (core/control/tvsl_discrete.py '
       'AUTO_GAINS_ESTIMATE, T = 2 ms: 215 at d = 0, 347 at d >= 1; without the inertia '
       'estimate AUTO_GAINS: 215, 53 at d = 1, 112 at d >= 2)', low=0.0),
    _p('tvsl.observer_bandwidth', 0.0, 'double', 'rad/s', 'tvsl_discrete: low-pass bandwidth '
       'of the lumped-error observer (core/control/observer.py); larger = quicker to reject d(t), less '
       'robust to an inertia error and the delay; .inf: no filter; 0: chosen for '
       'command_delay (T = 2 ms: no filter at d = 0, 178 at d >= 1; without the inertia '
       'estimate: none at d <= 1, 112 at d >= 2)', low=0.0),
    _p('tvsl.observer_window', 0, 'int', 'periods', "tvsl_discrete: samples of the observer's "
       'least-squares line (core/control/observer.py); longer = more robust, slower; 0: chosen for '
       'command_delay (6 at d = 0, 8 at d >= 1; without the inertia estimate: 6, 12 at d = 1, '
       '2 at d >= 2)', low=0, high=10000),
    _p('tvsl.inertia_estimate', True, 'bool', '-', 'tvsl_discrete: estimate D / D^ online '
       "(one factor, from the lumped error's step changes against D^ a: "
       'core/control/inertia_estimate.py) and use g D^ in the torque, the observer and the prediction; '
       'false: the fixed-gain loop (core/design/stability.py)'),
    _p('tvsl.observer_horizon', 0.0, 'double', 'periods', "tvsl_discrete: how far ahead of "
       "its newest sample the observer's line is read (core/control/observer.py); d + 1 reaches the "
       'step the command is held over, plus (1 - beta) / beta for the low-pass lag; 0: chosen '
       'for command_delay (1 at d = 0, 3.8 at d = 1, d + 2.3 at d >= 2; without the inertia '
       'estimate: 1 at d <= 1, 0.5 at d >= 2)', low=0.0, high=1000.0),
    _p('state_timeout', 25, 'int', 'periods', 'no joint_states for this many periods: stop '
       'commanding (publish the stop_action command) until states return', low=1, high=1000000),
    _p('autostart', True, 'bool', '-', 'configure and activate at start-up (false: wait for '
       '~/change_state, as a ros2_control set-up brings controllers up)', live=False),
    _p('stop_action', 'hold', 'string', '-', "command published on deactivate, shutdown "
       "(SIGINT, SIGTERM, an exception) and state timeout: 'zero' (torque off) or 'hold' "
       "(G^(q) of the nominal model at the last measured q, within effort_limits)",
       choices=STOP_ACTIONS),
    _p('applied_effort', 'state', 'string', '-', "what the law takes as the applied torque: "
       "'state' (joint_states.effort is the torque held over the step, as arm_sim publishes) "
       "or 'commands' (the law's own record of what it sent: for a robot whose effort is "
       "measured)", choices=('state', 'commands')),
) + SCHEDULING_PARAMS


def check_used_by_law(law: str, names) -> None:
    """ParameterError if a live change names a parameter `law` does not read.

    ``law`` is read-only, so a ``dsmc.*`` value set on a TVSL controller (or ``tvsl.*`` on a
    DSMC one) could never take effect: accepting it would report a retune that did not
    happen. Start-up files are not checked this way (one file may serve several laws).
    """
    unused = [nm for nm in names for pre, laws in LAW_GROUPS.items()
              if nm.startswith(pre) and law not in laws]
    if unused:
        pre = unused[0].split('.')[0] + '.'
        raise ParameterError(f'{", ".join(unused)}: not used by law {law!r} (law is read-only; '
                             f'{pre}* parameters apply to {", ".join(LAW_GROUPS[pre])})')


def _arr(params: dict, name: str) -> np.ndarray:
    return np.asarray(params[name], dtype=float)


def _model(spec: str):
    try:
        return load_model(spec)
    except ValueError as exc:
        raise ParameterError(f'model: {exc}') from None


def _friction(params: dict, model):
    vis, cou = _arr(params, 'friction.viscous'), _arr(params, 'friction.coulomb')
    if vis.size == 0 and cou.size == 0:
        return model
    n = model.n
    vis = per_joint(vis, 'friction.viscous', n, nonnegative=True, error=ParameterError) \
        if vis.size else model.friction.viscous
    cou = per_joint(cou, 'friction.coulomb', n, nonnegative=True, error=ParameterError) \
        if cou.size else model.friction.coulomb
    return model.with_friction(Friction(viscous=vis, coulomb=cou))


@dataclass(frozen=True)
class PlantSetup:
    """What arm_sim integrates: the true model, T, initial state, disturbance, limits, and
    ``commanded``: the model indices of its ``joints`` (command data[i] drives joint
    commanded[i]; the others are held)."""

    model: object
    sample_time: float
    q0: np.ndarray
    dq0: np.ndarray
    disturbance: Disturbance
    effort_limits: np.ndarray
    commanded: tuple = ()


def build_plant(params: dict) -> PlantSetup:
    """arm_sim's objects from its parameters (`PLANT_PARAMS` names); raises ParameterError."""
    p = {**defaults(PLANT_PARAMS), **params}
    check_bounds(PLANT_PARAMS, p)
    model = _friction(p, _model(p['model']))
    n = model.n

    def vec(name, empty):
        a = _arr(p, name)
        return np.full(n, empty) if a.size == 0 else per_joint(a, name, n, error=ParameterError)

    T = float(p['sample_time'])
    if not (T > 0.0 and math.isfinite(T)):
        raise ParameterError(f'sample_time = {T!r} must be > 0')
    amp = vec('disturbance.amplitude', 0.0)
    dist = Disturbance(amp, vec('disturbance.frequency', 0.0), vec('disturbance.phase', 0.0))
    lim = vec('effort_limits', np.inf)
    if _arr(p, 'effort_limits').size == 0:
        lim = np.array(model.effort_limits)  # the URDF's, inf where it gives none
    if np.any(lim <= 0.0):
        raise ParameterError(f'effort_limits = {lim.tolist()} must be > 0')
    try:
        commanded = resolve_joints(p['joints'], model)
    except ModelError as exc:
        raise ParameterError(str(exc)) from None
    return PlantSetup(model, T, vec('initial_positions', 0.0), vec('initial_velocities', 0.0),
                      dist, lim, commanded)


#: the controller parameters `controller_model` builds the nominal model from
MODEL_KEYS = ('model', 'joints', 'model_scale.inertia', 'model_scale.coriolis',
              'model_scale.gravity', 'model_scale.friction', 'friction.viscous',
              'friction.coulomb')


def controller_model(params: dict) -> ControllerModel:
    """The controller's nominal model: D^, C^, G^, F^ as scaled copies of `model` (the
    parameters of MODEL_KEYS)."""
    p = {**defaults(CONTROLLER_PARAMS), **params}
    model = _friction(p, _model(p['model']))
    scale = ModelScale(*(float(p[f'model_scale.{k}'])
                         for k in ('inertia', 'coriolis', 'gravity', 'friction')))
    try:
        idx = resolve_joints(p['joints'], model)
    except ModelError as exc:
        raise ParameterError(str(exc)) from None
    if idx == tuple(range(model.n)):
        return model.scaled(scale)
    return JointView(model, scale, p['joints'])  # another order or a subset (core/dynamics/joint_view.py)


def build_reference(params: dict, n: int, q_start=None):
    """SetPoint (target_positions, or `q_start` when empty) or Sinusoid."""
    p = {**defaults(CONTROLLER_PARAMS), **params}
    if p['reference.type'] == 'sinusoid':
        try:
            return Sinusoid(*(per_joint(_arr(p, f'reference.{k}'), f'reference.{k}', n,
                                        error=ParameterError)
                              for k in ('offset', 'amplitude', 'frequency', 'phase')))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
    target = _arr(p, 'target_positions')
    if target.size == 0:
        target = np.zeros(n) if q_start is None else np.asarray(q_start, dtype=float)
    if target.size != n:
        raise ParameterError(f'target_positions has {target.size} values, expected one per '
                             f'joint ({n})')
    return SetPoint(target)


def build_law(params: dict, model=None, q_start=None, reference=None):
    """smc_controller's law from its parameters; `model` defaults to `controller_model(params)`.

    `reference`, if given, is tracked instead of the parameters' (a trajectory taken on
    ``~/joint_trajectory``: core/control/trajectory.py, its points checked there); a tvsl law takes a
    SetPoint only.

    Raises
    ------
    ParameterError
        Naming the parameter and the rule it breaks (the law's DesignError is wrapped).
    """
    p = {**defaults(CONTROLLER_PARAMS), **params}
    check_bounds(CONTROLLER_PARAMS, p)
    law = p['law']
    if law not in LAW_NAMES:
        raise ParameterError(f'law = {law!r} must be one of {LAW_NAMES}')
    model = controller_model(p) if model is None else model
    n = model.n
    T = float(p['sample_time'])
    urdf = joint_limits(model)
    lim = _arr(p, 'effort_limits')
    if lim.size == 0:  # the URDF's
        lim = urdf.effort if np.any(np.isfinite(urdf.effort)) else None
    if reference is not None:
        ref = reference
    else:
        ref = build_reference(p, n, q_start)
        if _arr(p, 'target_positions').size:  # (a hold where the arm is measured: unchecked)
            _check_position_limits(ref, urdf, model.joint_names)
    try:
        delay = check_delay(p['command_delay'])
        if law in ('tvsl', 'tvsl_discrete'):
            if not isinstance(ref, SetPoint):
                raise ParameterError("tvsl laws drive a set-point: reference.type must be "
                                     "'setpoint'" if reference is None else
                                     'tvsl laws drive a set-point, not a spline')
            lines = dict(v_max=_v_max(p, urdf, model.joint_names), a_max=_arr(p, 'tvsl.a_max'),
                         c_f=_arr(p, 'tvsl.c_f'), gamma=_arr(p, 'tvsl.gamma'),
                         zeta=_arr(p, 'tvsl.zeta'), form=p['tvsl.form'],
                         boundary=_arr(p, 'tvsl.boundary'), sample_time=T, effort_limits=lim,
                         torque_feasible=bool(p['tvsl.torque_feasible']))
            if law == 'tvsl_discrete':  # the delay compensated inside, with its observer
                return DiscreteTvslLaw(
                    model, ref, **lines, command_delay=delay,
                    steer_rate=float(p['tvsl.steer_rate']) or None,
                    observer_bandwidth=float(p['tvsl.observer_bandwidth']) or None,
                    observer_window=int(p['tvsl.observer_window']) or None,
                    observer_horizon=float(p['tvsl.observer_horizon']) or None,
                    inertia_estimate=bool(p['tvsl.inertia_estimate']))
            law_obj = TvslLaw(model, ref, **lines)
            return DelayCompensated(law_obj, delay) if delay else law_obj
        dd = _arr(p, 'dsmc.delta_d')
        law_obj = DsmcLaw(model, ref, sample_time=T, lam=_arr(p, 'dsmc.lambda'),
                          h=_arr(p, 'dsmc.h'), delta_a=_arr(p, 'dsmc.delta_a'),
                          delta_d=np.eye(n) if dd.size == 0 else dd, p=float(p['dsmc.p']),
                          boundary=_arr(p, 'dsmc.boundary'), terminal=(law == 'dtsmc'),
                          effort_limits=lim)
        _check_sample_time_bound(p, law_obj, ref)
        return DelayCompensated(law_obj, delay) if delay else law_obj
    except DesignError as exc:
        raise ParameterError(str(exc)) from None


def _v_max(p: dict, urdf, names) -> np.ndarray:
    """tvsl.v_max, or the URDF's velocity limits when it is empty."""
    v = _arr(p, 'tvsl.v_max')
    if v.size:
        return v
    missing = [nm for nm, x in zip(names, urdf.velocity) if not math.isfinite(x)]
    if missing:
        raise ParameterError(f'tvsl.v_max is empty (the URDF velocity limits) but the URDF gives '
                             f'none for {missing}: set tvsl.v_max')
    return urdf.velocity


def _check_position_limits(ref, urdf, names) -> None:
    """A set-point outside the URDF's position limits is refused, naming the limit."""
    if not isinstance(ref, SetPoint):
        return
    for i, (nm, x, lo, hi) in enumerate(zip(names, ref.position.tolist(), urdf.lower.tolist(),
                                            urdf.upper.tolist())):
        if x < lo or x > hi:
            side = f'lower limit {lo:g}' if x < lo else f'upper limit {hi:g}'
            raise ParameterError(f'target_positions[{i}] = {x:g} for {nm} is outside its URDF '
                                 f'position limits [{lo:g}, {hi:g}]: it breaks the {side}')


def _check_sample_time_bound(p: dict, law: DsmcLaw, ref) -> None:
    band = _arr(p, 'dsmc.band_max')
    if band.size == 0:
        return
    band = per_joint(band, 'dsmc.band_max', law.n, positive=True)
    # Steady state on the surface: |-dX_d/T + lambda e_v| ~ |ddq_d|, so eps_max of eq. (34) is
    # delta_A + delta_D max|ddq_d| + h Delta_max (eq. 31 with |s| <= Delta_max).
    if isinstance(ref, Sinusoid):
        acc = np.abs(ref.amplitude) * ref.frequency**2
    elif hasattr(ref, 'peak_acceleration'):  # a trajectory's spline (core/control/trajectory.py)
        acc = ref.peak_acceleration()
    else:
        acc = np.zeros(law.n)
    eps_max = law.delta_a + law.delta_d @ acc + law.h * band
    t_max = sample_time_bound(band, eps_max, law.h, law.delta_a)
    if law.T >= t_max:
        raise DesignError(f'sample_time = {law.T:g} s is not below T_max = {t_max:.6g} s of eq. '
                          f'(34) for dsmc.band_max = {band.tolist()}')
