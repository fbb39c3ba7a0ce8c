"""A linear ARX plant with known coefficients: ground truth for estimators and controllers."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from pam_identify.arx import ArxModel
from pam_sim.disturbances import DisturbanceSchedule
from pam_sim.parameters import ConfigError, spec, validate
from pam_sim.plant import Measurement

__all__ = ['ArxPlantParams', 'ArxPlant']

# The ARX plant has no chambers; it reports this constant (2.5 bar gauge, the PAM plant's
# centre) so pressure topics stay finite.
REPORTED_PRESSURE = 1.01325e5 + 2.5e5


@dataclass(frozen=True)
class ArxPlantParams:
    """
    Coefficients of ``A(q⁻¹) y(k) = q⁻ᵈ B(q⁻¹) u(k) + c`` (eq. 8; naming of ``ArxModel``).

    The defaults are the paper's MGA model (Table 1: a1 = -1.953, a2 = 0.9532, b1 = 3e-5,
    b2 = 1.9e-4), used with ``y`` in rad. The paper's ``y`` is the joint angle in degrees, so
    this plant has the paper's poles and zero but 180/π times its gain; for the paper's gain
    in rad, scale ``b`` by π/180 (:meth:`from_model` does it for an ``ArxModel`` whose
    ``output_unit`` is ``'deg'``).
    """

    a: tuple[float, ...] = field(default=(-1.953, 0.9532), metadata=spec(
        '', 'a1..a_na of A(q^-1) (default: the paper\'s MGA model, Table 1)', -10.0, 10.0))
    b: tuple[float, ...] = field(default=(0.00003, 0.00019), metadata=spec(
        'rad/V', 'b1..b_nb of B(q^-1) (default: the paper\'s MGA model, Table 1)', -10.0, 10.0))
    delay: int = field(default=0, metadata=spec(
        'samples', 'extra dead time d beyond the one-sample lag of b1 (eq. 8)', 0, 100))
    integrator: bool = field(default=False, metadata=spec(
        '', 'A acts on the increments Δy (integrator-constrained CARIMA-like form)'))
    offset: float = field(default=0.0, metadata=spec(
        'rad', 'constant term c added every sample (eq. 8 with an offset)', -1.0, 1.0))
    noise_std: float = field(default=0.0, metadata=spec(
        'rad', 'standard deviation of white noise on the reported output (not fed back)',
        0.0, 1.0))
    sample_time: float = field(default=0.01, metadata=spec(
        's', 'sample period Ts', 1e-4, 1.0))
    input_offset: float = field(default=5.0, metadata=spec(
        'V', 'operating point subtracted from the valve voltage: u = voltage - this', 0.0, 10.0))
    voltage_min: float = field(default=0.0, metadata=spec(
        'V', 'lower saturation of the applied voltage (valve range)', 0.0, 10.0))
    voltage_max: float = field(default=10.0, metadata=spec(
        'V', 'upper saturation of the applied voltage (valve range)', 0.0, 10.0))
    load_input_gain: float = field(default=0.05, metadata=spec(
        'V/(N*m)', 'a load torque T acts as an input deviation -gain*T (0.05: roughly the '
        'voltage offset that holds a load on the PAM plant)', -10.0, 10.0))

    def __post_init__(self) -> None:
        object.__setattr__(self, 'a', tuple(float(v) for v in self.a))
        object.__setattr__(self, 'b', tuple(float(v) for v in self.b))
        validate(self)
        if not self.b:
            raise ConfigError('b needs at least one coefficient, got ()')
        if not self.voltage_min < self.voltage_max:
            raise ConfigError(f'voltage_min must be < voltage_max ({self.voltage_max} V), '
                              f'got {self.voltage_min!r}')
        if not self.voltage_min <= self.input_offset <= self.voltage_max:
            raise ConfigError(f'input_offset must lie in [voltage_min, voltage_max], '
                              f'got {self.input_offset!r}')

    @classmethod
    def from_model(cls, model: ArxModel, **overrides: float) -> ArxPlantParams:
        """Build the plant that realises ``model`` (output in rad), plus e.g. ``noise_std=...``."""
        model = model.in_unit('rad')
        return cls(a=model.a, b=model.b, delay=model.delay, integrator=model.integrator,
                   offset=model.offset, sample_time=model.sample_time,
                   input_offset=model.input_offset, **overrides)

    def to_model(self) -> ArxModel:
        """Return the true model of this plant as the shared :class:`ArxModel`."""
        return ArxModel(a=self.a, b=self.b, delay=self.delay, integrator=self.integrator,
                        offset=self.offset, sample_time=self.sample_time,
                        input_offset=self.input_offset)

    def changeable_names(self) -> tuple[str, ...]:
        """Names a scheduled ParameterChange may set: ``a1..``, ``b1..`` and scalar fields."""
        coefficients = tuple(f'a{i + 1}' for i in range(len(self.a))) + tuple(
            f'b{i + 1}' for i in range(len(self.b)))
        return coefficients + ('offset', 'noise_std', 'load_input_gain')

    def with_change(self, name: str, value: float) -> ArxPlantParams:
        """Return a copy with one changeable parameter set (``'a2'``, ``'offset'``, ...)."""
        if name not in self.changeable_names():
            raise ConfigError(f'ARX plant cannot change {name!r}; allowed: '
                              f'{", ".join(self.changeable_names())}')
        if name[0] in 'ab' and name[1:].isdigit():
            values = list(getattr(self, name[0]))
            values[int(name[1:]) - 1] = float(value)
            return dataclasses.replace(self, **{name[0]: tuple(values)})
        return dataclasses.replace(self, **{name: float(value)})


class ArxPlant:
    """
    Simulate ``A y = q⁻ᵈ B u + c`` sample by sample with the PAM plant's interface.

    ``step(v)`` holds the voltage ``v`` over ``[t_k, t_k+1)`` and returns ``y(k+1)``:
    ``y(k+1) = -a1 y(k) - ... - a_na y(k+1-na) + b1 u(k-d) + ... + b_nb u(k-d+1-nb) + c`` with
    ``u = sat(v) - input_offset - load_input_gain·T_load(t_k)``; the plant starts at rest at
    ``y = 0`` with zero input history. The reported position adds white noise; ``true_position``
    is the noise-free output.
    """

    def __init__(self, params: ArxPlantParams, schedule: DisturbanceSchedule | None = None,
                 seed: int = 0) -> None:
        self._initial_params = params
        self.schedule = schedule if schedule is not None else DisturbanceSchedule()
        self.seed = int(seed)
        for change in self.schedule.changes:
            try:
                params.with_change(change.name, change.value)
            except ConfigError as error:
                raise ConfigError(f'parameter change at {change.time} s: {error}') from None
        self.sample_time = params.sample_time
        self.reset()

    @property
    def params(self) -> ArxPlantParams:
        """Return the parameters in force now (after any scheduled change)."""
        return self._params

    @property
    def model(self) -> ArxModel:
        """Return the true model now."""
        return self._params.to_model()

    def reset(self) -> Measurement:
        """Back to t = 0 at rest (y = 0, zero input history); re-seed the noise; measure."""
        self._params = self._initial_params
        self._rng = np.random.default_rng(self.seed)
        self._step_count = 0
        self.time = 0.0
        self._next_change = 0
        self._compile()
        self._outputs = [0.0] * max(len(self._a_full), 1)      # y(k), y(k-1), ...
        self._previous_y = 0.0
        self._inputs = [0.0] * (self._params.delay + len(self._params.b))   # u(k-1), u(k-2), ...
        self._voltage = self._params.input_offset
        self._last_position: float | None = None
        self._apply_changes()
        return self._measure()

    def step(self, valve_voltage: float) -> Measurement:
        """Hold ``valve_voltage`` [V] over one period; return the measurement at its end."""
        self._apply_changes()
        p = self._params
        v = float(valve_voltage)
        if v != v:
            v = p.input_offset
        v = min(max(v, p.voltage_min), p.voltage_max)
        self._voltage = v
        u = v - p.input_offset
        if self.schedule.has_loads or self.schedule.permanent_load:
            u -= p.load_input_gain * self.schedule.load_torque(self.time)
        inputs = self._inputs
        inputs.insert(0, u)
        inputs.pop()
        y_new = p.offset
        for i, b_i in enumerate(p.b):
            y_new += b_i * inputs[p.delay + i]
        outputs = self._outputs
        for i, a_i in enumerate(self._a_full):
            y_new -= a_i * outputs[i]
        self._previous_y = outputs[0]
        outputs.insert(0, y_new)
        outputs.pop()
        self._step_count += 1
        self.time = self._step_count * self.sample_time
        return self._measure()

    def _compile(self) -> None:
        a_full = np.concatenate(([1.0], self._params.a))
        if self._params.integrator:
            a_full = np.convolve(a_full, [1.0, -1.0])
        self._a_full = tuple(float(v) for v in a_full[1:])

    def _apply_changes(self) -> None:
        changes = self.schedule.changes
        tolerance = 1e-9 * self.sample_time
        while (self._next_change < len(changes)
               and changes[self._next_change].time <= self.time + tolerance):
            change = changes[self._next_change]
            self._params = self._params.with_change(change.name, change.value)
            self._next_change += 1
            self._compile()

    def _measure(self) -> Measurement:
        y = self._outputs[0]
        position = y
        if self._params.noise_std > 0.0:
            position += self._params.noise_std * float(self._rng.standard_normal())
        velocity = 0.0 if self._last_position is None else \
            (position - self._last_position) / self.sample_time
        self._last_position = position
        return Measurement(time=self.time, position=position, velocity=velocity, effort=0.0,
                           pressure_agonist=REPORTED_PRESSURE,
                           pressure_antagonist=REPORTED_PRESSURE,
                           applied_voltage=self._voltage,
                           load_torque=self.schedule.load_torque(self.time),
                           true_position=y,
                           true_velocity=(y - self._previous_y) / self.sample_time)
