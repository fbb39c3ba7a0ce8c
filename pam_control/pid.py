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
    PID gains in SI units (rad), tuned on the simulated PAM joint by ``bench/tune_pid.py``.

    Starting point: DESIGN.md's prototype gains 0.015 V/°, 0.005 V/(°·s), 0.0005 V·s/°
    (``math.degrees`` of them: 0.859 V/rad, 0.286 V/(rad·s), 0.0286 V·s/rad), Tf = 20 ms,
    derivative on the error, no feed-forward. On ``PamJointPlant`` they give 21 % overshoot and
    3.7 s settling on the ladder: its near-centre velocity gain (166–403 °/s/V) puts the loop
    about 1.5× above the prototype's, near its lightly damped ≈ 2.5 Hz mode (0.010 V/° gives
    the prototype's 1.5 % and 7.8° sine RMS back). The defaults are the procedure's result,
    rounded: Nelder–Mead on ladder + load-step figures, derivative on the measurement (it
    scored better than on the error), then the velocity feed-forward with the least sine RMS
    (0.19 V·s/rad ≈ 1 / 300 °/s/V, the inverse of the plant's velocity gain).
    """

    kp: float = field(default=1.05, metadata=spec(
        'V/rad', 'proportional gain (tuned; DESIGN prototype: 0.015 V/deg)', 0.0, 1e3))
    ki: float = field(default=0.28, metadata=spec(
        'V/(rad*s)', 'integral gain (tuned; DESIGN prototype: 0.005 V/(deg*s))', 0.0, 1e3))
    kd: float = field(default=0.075, metadata=spec(
        'V*s/rad', 'derivative gain (tuned; DESIGN prototype: 0.0005 V*s/deg)', 0.0, 1e3))
    derivative_filter: float = field(default=0.014, metadata=spec(
        's', 'time constant of the first-order filter on the derivative term (0: none)',
        0.0, 10.0))
    tracking_time_constant: float = field(default=0.0, metadata=spec(
        's', 'back-calculation anti-windup time constant Tt; 0 picks control_toolbox\'s '
        'default sqrt(kd/ki) (or kp/ki without kd)', 0.0, 100.0))
    velocity_feedforward: float = field(default=0.19, metadata=spec(
        'V*s/rad', 'gain on the reference velocity from the preview (0: off)', 0.0, 100.0))
    feedforward_step_threshold: float = field(default=0.02, metadata=spec(
        'rad', 'a reference increment per sample larger than this is a step: no velocity '
        'feed-forward from it (a one-sample impulse of kff*step/Ts otherwise)', 0.0, 10.0))
    derivative_on_measurement: bool = field(default=True, metadata=spec(
        '', 'derivative of -y instead of the error: no derivative kick at a reference step '
        '(control_toolbox: pass error_dot = -dy/dt)'))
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
        d_f   = (Tf d_f + kd (x - x_prev)) / (Tf + Ts)

    with ``e = r(t_k) - y(t_k)``, ``x = e`` (control_toolbox's ``compute_command(error, dt)``)
    or ``x = -y`` with ``derivative_on_measurement`` (``compute_command(error, error_dot, dt)``
    fed ``error_dot = -ẏ``: no derivative kick at a reference step), ``ṙ = (r(t_k + Ts) -
    r(t_k)) / Ts`` from the preview, taken as 0 when ``|r(t_k + Ts) - r(t_k)|`` exceeds
    ``feedforward_step_threshold`` (a step has no velocity to feed forward), and the derivative
    filter (first order, time constant ``Tf``) that ``control_toolbox`` leaves to the user. The
    model argument is ignored: this is the model-free baseline.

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
        """Forget the integral, the derivative state and the last differentiated value."""
        self._integral = 0.0
        self._derivative = 0.0
        self._differentiated_last = math.nan
        self.diagnostics = ControllerDiagnostics(0.0, self.config.output_offset, False, False,
                                                 self.name)

    def prepare(self, model: ArxModel) -> None:
        """Nothing to do: the PID uses no model."""

    def compute(self, y: float, reference: np.ndarray, model: ArxModel | None = None) -> float:
        """Valve voltage [V] for the angle ``y`` [rad] and ``reference[i] = r(t_k + i·Ts)``."""
        y = float(y)
        c = self.config
        ts = c.sample_time
        r0 = float(reference[0])
        error = r0 - y
        if not math.isfinite(error):
            self._differentiated_last = math.nan     # no derivative across the missing sample
            self.diagnostics = ControllerDiagnostics(error, c.output_offset, False, False,
                                                     self.name)
            return saturate(c.output_offset, c.u_min, c.u_max)
        differentiated = -y if c.derivative_on_measurement else error
        if self._differentiated_last == self._differentiated_last:
            self._derivative = (c.derivative_filter * self._derivative
                                + c.kd * (differentiated - self._differentiated_last)) / (
                                    c.derivative_filter + ts)
        self._differentiated_last = differentiated
        raw = c.output_offset + c.kp * error + self._integral + self._derivative
        if c.velocity_feedforward and len(reference) > 1:
            increment = float(reference[1]) - r0
            if abs(increment) <= c.feedforward_step_threshold:
                raw += c.velocity_feedforward * increment / ts
        u = saturate(raw, c.u_min, c.u_max)
        if c.ki:        # as control_toolbox: no integral, nothing to unwind (it would wind up)
            self._integral += ts * (c.ki * error + (u - raw) / self._tt)
        self.diagnostics = ControllerDiagnostics(error, raw, u != raw, False, self.name)
        return u
