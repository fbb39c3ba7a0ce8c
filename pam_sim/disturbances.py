"""Scenario schedules for the simulated joint: load torques and parameter changes over time."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from pam_sim.parameters import ConfigError

__all__ = ['LoadEvent', 'ParameterChange', 'DisturbanceSchedule']


@dataclass(frozen=True)
class LoadEvent:
    """
    An external load torque switched on at ``time``.

    Attributes
    ----------
    time : float
        Start time [s], >= 0.
    torque : float
        Final load torque [N·m]; a positive load pushes the joint towards -θ
        (it enters the joint equation as ``-T_load``).
    duration : float
        How long the load acts [s] (``inf``: until the end of the run); it ends as a step.
    ramp_time : float
        Rise time of a linear ramp from 0 to ``torque`` [s]; 0 gives a step.

    """

    time: float
    torque: float
    duration: float = math.inf
    ramp_time: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time) and self.time >= 0.0):
            raise ConfigError(f'load time must be finite and >= 0 s, got {self.time!r}')
        if not math.isfinite(self.torque):
            raise ConfigError(f'load torque must be finite, got {self.torque!r}')
        if not self.duration > 0.0:
            raise ConfigError(f'load duration must be > 0 s (inf: permanent), '
                              f'got {self.duration!r}')
        if not (math.isfinite(self.ramp_time) and self.ramp_time >= 0.0):
            raise ConfigError(f'load ramp_time must be finite and >= 0 s, got {self.ramp_time!r}')

    def torque_at(self, t: float) -> float:
        """Load torque of this event at time ``t`` [s] → [N·m]."""
        elapsed = t - self.time
        if elapsed < 0.0 or elapsed >= self.duration:
            return 0.0
        if elapsed < self.ramp_time:
            return self.torque * elapsed / self.ramp_time
        return self.torque


@dataclass(frozen=True)
class ParameterChange:
    """
    Set the plant parameter ``name`` to ``value`` from ``time`` [s] on (e.g. ``'inertia'``).

    The plant checks ``name`` and ``value`` against its own parameter specs when it is built.
    """

    time: float
    name: str
    value: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time) and self.time >= 0.0):
            raise ConfigError(f'parameter change time must be finite and >= 0 s, '
                              f'got {self.time!r}')
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f'parameter change needs a parameter name, got {self.name!r}')
        if isinstance(self.value, bool) or not isinstance(self.value, (int, float)):
            raise ConfigError(f'parameter change value must be a number, got {self.value!r}')


@dataclass(frozen=True)
class DisturbanceSchedule:
    """
    Everything a scenario does to the plant over time.

    Attributes
    ----------
    loads : tuple of LoadEvent
        Load steps and ramps; overlapping events add up.
    permanent_load : float
        Extra load torque present from t = 0 [N·m].
    changes : tuple of ParameterChange
        Parameter changes, applied in time order at the first sample period starting at or
        after their time.

    """

    loads: tuple[LoadEvent, ...] = ()
    permanent_load: float = 0.0
    changes: tuple[ParameterChange, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, 'loads', tuple(self.loads))
        object.__setattr__(self, 'changes',
                           tuple(sorted(self.changes, key=lambda change: change.time)))
        if not math.isfinite(self.permanent_load):
            raise ConfigError(f'permanent_load must be finite, got {self.permanent_load!r}')

    @property
    def has_loads(self) -> bool:
        """Tell whether some load varies with time (else the load is ``permanent_load``)."""
        return bool(self.loads)

    def load_torque(self, t: float) -> float:
        """Total external load torque at time ``t`` [s] → [N·m]."""
        total = self.permanent_load
        for event in self.loads:
            total += event.torque_at(t)
        return total

    @classmethod
    def from_arrays(cls, load_times: Sequence[float] = (), load_torques: Sequence[float] = (),
                    load_durations: Sequence[float] = (), load_ramps: Sequence[float] = (),
                    permanent_load: float = 0.0, change_times: Sequence[float] = (),
                    change_names: Sequence[str] = (),
                    change_values: Sequence[float] = ()) -> DisturbanceSchedule:
        """
        Build a schedule from parallel arrays (the shape ROS parameters take).

        ``load_durations`` and ``load_ramps`` may be empty (all loads permanent, all steps);
        otherwise every array of a group must have the same length. A duration of ``inf``
        (YAML ``.inf``) is permanent.
        """
        n_loads = len(load_times)
        if len(load_torques) != n_loads:
            raise ConfigError(f'load_torques has {len(load_torques)} values but load_times has '
                              f'{n_loads}')
        durations = list(load_durations) if len(load_durations) else [math.inf] * n_loads
        ramps = list(load_ramps) if len(load_ramps) else [0.0] * n_loads
        for name, values in (('load_durations', durations), ('load_ramps', ramps)):
            if len(values) != n_loads:
                raise ConfigError(f'{name} has {len(values)} values but load_times has '
                                  f'{n_loads} (give one per load or none)')
        n_changes = len(change_times)
        if len(change_names) != n_changes or len(change_values) != n_changes:
            raise ConfigError(f'change_times, change_names and change_values must have the same '
                              f'length, got {n_changes}, {len(change_names)}, '
                              f'{len(change_values)}')
        loads = tuple(LoadEvent(float(t), float(tau), float(d), float(r))
                      for t, tau, d, r in zip(load_times, load_torques, durations, ramps))
        changes = tuple(ParameterChange(float(t), str(name), float(value))
                        for t, name, value in zip(change_times, change_names, change_values))
        return cls(loads=loads, permanent_load=float(permanent_load), changes=changes)
