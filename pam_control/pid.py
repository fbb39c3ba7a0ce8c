"""The PID baseline, as ROS 2 ``control_toolbox::Pid`` gives it, around the valve's centre."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pam_control.law_common import ControllerDiagnostics, VALVE_MAX, VALVE_MIN, saturate
from pam_identify.arx import ArxModel
from pam_sim.parameters import spec, validate

__all__ = ['PidConfig', 'PidLaw']


@dataclass(frozen=True)
class PidConfig:
    """
    PID gains in SI units (rad).

    The defaults are DESIGN.md's 0.015 V/°, 0.005 V/(°·s), 0.0005 V·s/° converted by
    ``math.degrees`` (× 180/π).
    """

    kp: float = field(default=math.degrees(0.015), metadata=spec(
        'V/rad', 'proportional gain (0.015 V/deg)', 0.0, 1e3))
    ki: float = field(default=math.degrees(0.005), metadata=spec(
        'V/(rad*s)', 'integral gain (0.005 V/(deg*s))', 0.0, 1e3))
    kd: float = field(default=math.degrees(0.0005), metadata=spec(
        'V*s/rad', 'derivative gain (0.0005 V*s/deg)', 0.0, 1e3))
    derivative_filter: float = field(default=0.02, metadata=spec(
        's', 'time constant of the first-order filter on the derivative term (0: none)',
        0.0, 10.0))
    tracking_time_constant: float = field(default=0.0, metadata=spec(
        's', 'back-calculation anti-windup time constant Tt; 0 picks control_toolbox\'s '
        'default sqrt(kd/ki) (or kp/ki without kd)', 0.0, 100.0))
    velocity_feedforward: float = field(default=0.0, metadata=spec(
        'V*s/rad', 'gain on the reference velocity from the preview (0: off)', 0.0, 100.0))
    output_offset: float = field(default=5.0, metadata=spec(
        'V', 'output at zero error: the valve\'s closed centre', 0.0, 10.0))
    sample_time: float = field(default=0.01, metadata=spec(
        's', 'sample period Ts', 1e-4, 1.0, exclusive_minimum=True))
    u_min: float = field(default=VALVE_MIN, metadata=spec('V', 'lowest output', 0.0, 10.0))
    u_max: float = field(default=VALVE_MAX, metadata=spec('V', 'highest output', 0.0, 10.0))

    def __post_init__(self) -> None:
        validate(self)


class PidLaw:
    """
    PID with a filtered derivative, back-calculation anti-windup and velocity feed-forward.

    Notes
    -----
    As ``control_toolbox::Pid::compute_command`` (antiwindup strategy ``back_calculation``)::

        u_raw = offset + kp e + i + d_f + kff ṙ,       u = sat(u_raw, u_min, u_max)
        i    += Ts (ki e + (u - u_raw) / Tt)
        d_f   = (Tf d_f + kd (e - e_prev)) / (Tf + Ts)

    with ``e = r(t_k) - y(t_k)``, ``ṙ = (r(t_k + Ts) - r(t_k)) / Ts`` from the preview, and the
    derivative filter (first order, time constant ``Tf``) that ``control_toolbox`` leaves to the
    user. The model argument is ignored: this is the model-free baseline.

    """

    name = 'pid'

    def __init__(self, config: PidConfig | None = None) -> None:
        self.config = config if config is not None else PidConfig()
        c = self.config
        if c.tracking_time_constant > 0.0:
            self._tt = c.tracking_time_constant
        elif c.ki > 0.0:
            self._tt = math.sqrt(c.kd / c.ki) if c.kd > 0.0 else c.kp / c.ki
        else:
            self._tt = math.inf
        self._tt = self._tt if self._tt > 0.0 else c.sample_time
        self.reset()

    def reset(self) -> None:
        """Forget the integral, the derivative state and the last error."""
        self._integral = 0.0
        self._derivative = 0.0
        self._error_last = math.nan
        self.diagnostics = ControllerDiagnostics(0.0, self.config.output_offset, False, False,
                                                 self.name)

    def compute(self, y: float, reference: np.ndarray, model: ArxModel | None = None) -> float:
        """Valve voltage [V] for the angle ``y`` [rad] and ``reference[i] = r(t_k + i·Ts)``."""
        y = float(y)
        c = self.config
        ts = c.sample_time
        r0 = float(reference[0])
        error = r0 - y
        if not math.isfinite(error):
            self.diagnostics = ControllerDiagnostics(error, c.output_offset, False, False,
                                                     self.name)
            return saturate(c.output_offset, c.u_min, c.u_max)
        if self._error_last == self._error_last:
            self._derivative = (c.derivative_filter * self._derivative
                                + c.kd * (error - self._error_last)) / (c.derivative_filter + ts)
        self._error_last = error
        raw = c.output_offset + c.kp * error + self._integral + self._derivative
        if c.velocity_feedforward and len(reference) > 1:
            raw += c.velocity_feedforward * (float(reference[1]) - r0) / ts
        u = saturate(raw, c.u_min, c.u_max)
        self._integral += ts * (c.ki * error + (u - raw) / self._tt)
        self.diagnostics = ControllerDiagnostics(error, raw, u != raw, False, self.name)
        return u
