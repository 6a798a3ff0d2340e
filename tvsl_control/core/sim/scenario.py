"""Scenarios: the ROS parameter files in config/ read as plain dicts, runnable in-process.

A scenario file holds ``arm_sim`` and ``smc_controller`` sections in the ``ros__parameters``
form a ROS 2 user passes with ``--params-file``. Reading the same file here keeps the in-process
simulation and the three-process pipeline on identical settings.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from ..params.tables import (CONTROLLER_PARAMS, PLANT_PARAMS, build_law, build_plant,
                     controller_model, defaults)
from .loop import SimResult, simulate

SCENARIOS = {
    'paper000': 'paper000_tvsl.yaml',
    'paper001_dlsmc': 'paper001_dlsmc.yaml',
    'paper001_dtsmc': 'paper001_dtsmc.yaml',
    'panda': 'panda_tvsl.yaml',  # a real 7-joint arm from example-robot-data (issue 12)
    'xarm7': 'xarm7_tvsl.yaml',  # 7 joints, no gripper (issue 10)
    # trajectories sent by tvsl_demo on smc_controller/joint_trajectory (issue 28)
    'scara_trajectories': 'paper001_dtsmc_trajectories.yaml',
    'xarm7_waypoints': 'xarm7_waypoints.yaml',
}


class ScenarioError(ValueError):
    """A scenario name or file that cannot be used."""


def config_dir() -> Path:
    """config/ of the source tree, or share/tvsl_control/config of an install."""
    here = Path(__file__).resolve()
    candidates = [here.parents[3] / 'config']
    for parent in here.parents:
        candidates.append(parent / 'share' / 'tvsl_control' / 'config')
    for c in candidates:
        if (c / SCENARIOS['paper000']).is_file():
            return c
    raise ScenarioError('cannot find the config/ directory with the scenario files')


def flatten(d: dict, prefix: str = '') -> dict:
    """{'tvsl': {'v_max': x}} -> {'tvsl.v_max': x}, as ROS flattens nested parameters."""
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, key + '.'))
        else:
            out[key] = v
    return out


@dataclass(frozen=True)
class Scenario:
    """Parameters per node (flat dicts) and the file they came from."""

    name: str
    path: Path
    plant: dict
    controller: dict

    def with_overrides(self, plant: dict | None = None, controller: dict | None = None):
        return Scenario(self.name, self.path, {**self.plant, **(plant or {})},
                        {**self.controller, **(controller or {})})

    def simulate(self, duration: float | None = None, substeps: int | None = None,
                 reference=None) -> SimResult:
        """Run the scenario in-process (same settings as the node pipeline in lockstep);
        `reference`: tracked instead of the parameters' (e.g. a trajectory's spline)."""
        setup = build_plant(self.plant)
        # the law's joints (its model's: a subset or another order of the arm's, core/dynamics/joint_view.py)
        # from the state, as smc_controller takes them by name from joint_states
        model = controller_model(self.controller)
        names = setup.model.joint_names
        missing = [j for j in model.joint_names if j not in names]
        if missing:
            raise ScenarioError(f'{self.name}: the controller\'s joints {missing} are not '
                                f'joints of the plant\'s model {setup.model.name}')
        if len(model.joint_names) != len(setup.commanded):
            raise ScenarioError(f'{self.name}: the controller answers for '
                                f'{len(model.joint_names)} joints, arm_sim takes commands for '
                                f'{len(setup.commanded)} (its joints)')
        q_start = setup.q0[[names.index(j) for j in model.joint_names]]
        law = build_law(self.controller, model=model, q_start=q_start, reference=reference)
        dur = float(self.plant.get('duration') or 10.0) if duration is None else duration
        if substeps is None:      # arm_sim's default, from the same table: runs stay equal
            substeps = self.plant.get('substeps', defaults(PLANT_PARAMS)['substeps'])
        sub = int(substeps)
        applied = self.controller.get('applied_effort',
                                      defaults(CONTROLLER_PARAMS)['applied_effort'])
        return simulate(setup.model, law, sample_time=setup.sample_time, duration=dur,
                        q0=setup.q0, dq0=setup.dq0, disturbance=setup.disturbance, substeps=sub,
                        effort_limits=setup.effort_limits,
                        command_delay=int(self.plant.get('command_delay', 0)),
                        commanded=setup.commanded, applied_effort=applied == 'state')


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario by name (`SCENARIOS`) or by path to a parameter file."""
    path = Path(name_or_path)
    if name_or_path in SCENARIOS:
        path = config_dir() / SCENARIOS[name_or_path]
    if not path.is_file():
        raise ScenarioError(f'unknown scenario {name_or_path!r}: not one of '
                            f'{sorted(SCENARIOS)} and not a file')
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: not valid YAML ({exc.__class__.__name__})') from None

    def section(node):
        sec = doc.get(node, {}) or {}
        return flatten(sec.get('ros__parameters', {}) or {})

    return Scenario(path.stem if name_or_path not in SCENARIOS else name_or_path, path,
                    section('arm_sim'), section('smc_controller'))

