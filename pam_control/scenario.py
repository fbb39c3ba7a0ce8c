"""
Experiment scenario files: trajectory, disturbances, plant and node overrides (ROS-free).

A scenario file (``params/scenarios/<name>.yaml``)::

    scenario:
      name: ladder                  # must match the file name
      description: The paper's ladder (Figure 10)
      figure: '10'                  # the paper's figure it reproduces ('' if none)
      duration: 20.0                # simulated time [s]
      seed: 1                       # plant noise seed (the PRBS seed is a trajectory field)
      law: gpc                      # law used when pam_experiment gets no --law ('' = none)
      trajectory: {mode: ladder}    # trajectory_generator parameters (TrajectoryConfig)
      disturbance:                  # joint_sim disturbance.* parameters (DisturbanceSchedule)
        load_times: [11.0]
        load_torques: [0.8]         # N·m; positive pushes the joint towards -θ
        load_durations: [1.0]       # s, .inf = permanent
      plant: {inertia: 0.03}        # joint_sim plant parameters (PamJointParams fields)
      estimator: {forgetting: fixed, forgetting_factor: 0.97}   # mrls_estimator parameters
      controller: {}                # mvc_controller parameters
      metrics: {}                   # MetricsConfig fields

Angles in rad, times in s (REP-103). Trajectory, disturbance, plant and metrics sections are
checked here against their dataclass specs; the estimator and controller sections are handed to
the nodes, which refuse a bad value themselves.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from pam_control.metrics import MetricsConfig
from pam_control.trajectory import TrajectoryConfig, check_config
from pam_sim.disturbances import DisturbanceSchedule
from pam_sim.parameters import ConfigError, validate
from pam_sim.plant import PamJointParams
from pam_sim.yaml_file import YamlFileError, read_yaml

__all__ = ['ScenarioError', 'Scenario', 'LAWS', 'DISTURBANCE_KEYS',
           'params_dirs', 'shipped_model_file', 'load_scenario', 'find_scenario',
           'scenario_names']

LAWS = ('mvc', 'gpc', 'pid')
DISTURBANCE_KEYS = ('load_times', 'load_torques', 'load_durations', 'load_ramps',
                    'permanent_load', 'change_times', 'change_names', 'change_values')
PACKAGE = 'pam_manipulator'
SHIPPED_MODEL = 'sim_joint_gpc.yaml'
_SECTIONS = ('name', 'description', 'figure', 'duration', 'seed', 'law', 'trajectory',
             'disturbance', 'plant', 'estimator', 'controller', 'metrics')


class ScenarioError(ValueError):
    """A scenario file is missing, unreadable or inconsistent (the message names it)."""


@dataclass(frozen=True)
class Scenario:
    """One experiment: what the reference does, what happens to the plant, which overrides."""

    name: str
    duration: float
    trajectory: TrajectoryConfig
    description: str = ''
    figure: str = ''
    seed: int = 0
    law: str = ''
    disturbance: Mapping[str, Any] = field(default_factory=dict)
    plant: Mapping[str, Any] = field(default_factory=dict)
    estimator: Mapping[str, Any] = field(default_factory=dict)
    controller: Mapping[str, Any] = field(default_factory=dict)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    path: Path | None = None

    @property
    def schedule(self) -> DisturbanceSchedule:
        """Return the disturbance schedule joint_sim builds from the ``disturbance`` section."""
        return DisturbanceSchedule.from_arrays(**self.disturbance)

    @property
    def open_loop(self) -> bool:
        """Tell whether this is a PRBS run: no controller, the generator drives the valve."""
        return self.trajectory.mode == 'prbs'

    def disturbance_events(self) -> list[tuple[float, str]]:
        """``(time, label)`` of every load switched on or off and every parameter change."""
        events = []
        for load in self.schedule.loads:
            events.append((load.time, f'load {load.torque:+.2f} N·m on'))
            end = load.time + load.duration
            if math.isfinite(end) and end < self.duration:
                events.append((end, f'load {load.torque:+.2f} N·m off'))
        for change in self.schedule.changes:
            events.append((change.time, f'{change.name} -> {change.value:g}'))
        return sorted(e for e in events if e[0] < self.duration)


def _section(document: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    value = document.get(key) or {}
    if not isinstance(value, Mapping):
        raise ScenarioError(f'{where}: {key} must be a mapping, got {value!r}')
    return dict(value)


def _tuples(values: Mapping[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}


def _type_error(name: str, value: Any, default: Any) -> str | None:
    """Why ``value`` cannot replace ``default`` (same kind: number, int, bool, str, list)."""
    def is_number(item: Any) -> bool:
        return isinstance(item, (int, float)) and not isinstance(item, bool)

    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = is_number(value)
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, tuple):
        ok = isinstance(value, (list, tuple)) and all(
            is_number(item) if all(is_number(d) for d in default) else isinstance(item, str)
            for item in value)
    else:
        ok = True
    return None if ok else f'{name} must be like {default!r}, got {value!r}'


def _dataclass_from(config_type: type, values: Mapping[str, Any], where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ScenarioError(f'{where}: unknown field(s) {", ".join(unknown)}')
    defaults = config_type()
    for name, value in values.items():
        reason = _type_error(name, value, getattr(defaults, name))
        if reason:
            raise ScenarioError(f'{where}: {reason}')
    try:
        config = config_type(**_tuples(values))
        validate(config)
    except (ConfigError, TypeError) as err:
        raise ScenarioError(f'{where}: {err}') from None
    return config


def scenario_from_mapping(document: Mapping[str, Any], where: str = 'scenario',
                          path: Path | None = None) -> Scenario:
    """Build and check a :class:`Scenario` from the ``scenario:`` mapping of a file."""
    unknown = sorted(set(document) - set(_SECTIONS))
    if unknown:
        raise ScenarioError(f'{where}: unknown key(s) {", ".join(unknown)}')
    name = document.get('name')
    if not isinstance(name, str) or not name:
        raise ScenarioError(f'{where}: name must be a non-empty string, got {name!r}')
    duration = document.get('duration')
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) \
            or not 0 < duration <= 3600:
        raise ScenarioError(f'{where}: duration must be in (0, 3600] s, got {duration!r}')
    seed = document.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f'{where}: seed must be an integer >= 0, got {seed!r}')
    law = document.get('law') or ''
    if law and law not in LAWS:
        raise ScenarioError(f'{where}: law must be one of {", ".join(LAWS)}, got {law!r}')
    trajectory = _dataclass_from(TrajectoryConfig, _section(document, 'trajectory', where),
                                 f'{where}: trajectory')
    try:
        check_config(trajectory)
    except ConfigError as err:
        raise ScenarioError(f'{where}: trajectory: {err}') from None
    disturbance = _section(document, 'disturbance', where)
    unknown = sorted(set(disturbance) - set(DISTURBANCE_KEYS))
    if unknown:
        raise ScenarioError(f'{where}: disturbance: unknown key(s) {", ".join(unknown)} '
                            f'(known: {", ".join(DISTURBANCE_KEYS)})')
    try:
        DisturbanceSchedule.from_arrays(**disturbance)
    except (ConfigError, TypeError, ValueError) as err:
        raise ScenarioError(f'{where}: disturbance: {err}') from None
    plant = _section(document, 'plant', where)
    _dataclass_from(PamJointParams, plant, f'{where}: plant')
    metrics = _dataclass_from(MetricsConfig, _section(document, 'metrics', where),
                              f'{where}: metrics')
    return Scenario(
        name=name, duration=float(duration), trajectory=trajectory,
        description=str(document.get('description') or ''),
        figure=str(document.get('figure') or ''), seed=seed, law=law,
        disturbance=disturbance, plant=plant,
        estimator=_section(document, 'estimator', where),
        controller=_section(document, 'controller', where), metrics=metrics, path=path)


def load_scenario(path: Path | str) -> Scenario:
    """Read and check the scenario file ``path`` (raises :class:`ScenarioError`)."""
    path = Path(path)
    try:
        document = read_yaml(path)
    except OSError as err:
        raise ScenarioError(f'cannot read scenario {str(path)!r}: {err.strerror}') from None
    except YamlFileError as err:
        raise ScenarioError(f'scenario {err}') from None
    if not isinstance(document, dict) or not isinstance(document.get('scenario'), dict):
        raise ScenarioError(f'{path}: expected a mapping with a "scenario:" section')
    scenario = scenario_from_mapping(document['scenario'], str(path), path)
    if scenario.name != path.stem:
        raise ScenarioError(f'{path}: name {scenario.name!r} does not match the file name')
    return scenario


def params_dirs(*parts: str) -> list[Path]:
    """
    Where the package's ``params/<parts>`` folder can be, in the order to look.

    The source tree (an editable or virtual-environment install), then the package's share
    directory from the ament index (a colcon install, as ``ros2 run`` finds it), then
    ``sys.prefix/share`` (a plain ``pip install``).
    """
    directories = [Path(__file__).resolve().parents[1] / 'params']
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
    except ImportError:
        pass
    else:
        try:
            directories.append(Path(get_package_share_directory(PACKAGE)) / 'params')
        except (PackageNotFoundError, OSError):    # not in the index, or no index at all
            pass
    directories.append(Path(sys.prefix) / 'share' / PACKAGE / 'params')
    return [directory.joinpath(*parts) for directory in directories]


def shipped_model_file() -> Path | None:
    """Return the simulated joint's model shipped in ``params/models`` (None: not found)."""
    return next((path for path in (d / SHIPPED_MODEL for d in params_dirs('models'))
                 if path.is_file()), None)


def find_scenario(name_or_path: str) -> Scenario:
    """Load a scenario by file path, or by name from the package's ``params/scenarios``."""
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml') or candidate.exists():
        return load_scenario(candidate)
    for directory in params_dirs('scenarios'):
        path = directory / f'{name_or_path}.yaml'
        if path.exists():
            return load_scenario(path)
    known = ', '.join(scenario_names()) or 'none found'
    raise ScenarioError(f'no scenario {name_or_path!r} (known: {known})')


def scenario_names() -> list[str]:
    """Names of the scenario files shipped with the package."""
    for directory in params_dirs('scenarios'):
        if directory.is_dir():
            return sorted(p.stem for p in directory.glob('*.yaml'))
    return []
