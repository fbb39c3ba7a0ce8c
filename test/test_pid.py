"""PID baseline: integral action, back-calculation anti-windup, derivative filter, feed-forward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.laws import make_law
from pam_control.pid import PidConfig
from pam_identify.arx import ArxModel
from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.disturbances import DisturbanceSchedule, LoadEvent

PAM_LIKE = ArxModel(a=(-0.986, -0.473, 0.521), b=(0.0023, 0.0013, 0.00186), delay=1,
                    integrator=True)


def close_loop(law, reference: np.ndarray, schedule: DisturbanceSchedule | None = None,
               **plant_overrides: float):
    plant = ArxPlant(ArxPlantParams.from_model(PAM_LIKE, **plant_overrides), schedule=schedule)
    measurement = plant.reset()
    n = len(reference) - 2
    y, u = np.zeros(n), np.zeros(n)
    for k in range(n):
        y[k] = measurement.position
        u[k] = law.compute(y[k], reference[k:k + 2], None)
        measurement = plant.step(u[k])
    return y, u


def test_default_gains_are_the_design_gains_in_rad() -> None:
    config = PidConfig()
    assert config.kp == pytest.approx(0.015 * 180 / math.pi)
    assert config.ki == pytest.approx(0.005 * 180 / math.pi)
    assert config.kd == pytest.approx(0.0005 * 180 / math.pi)
    assert config.output_offset == 5.0


def test_zero_steady_state_error_under_constant_load() -> None:
    reference = np.full(3000, math.radians(10.0))
    schedule = DisturbanceSchedule(loads=(LoadEvent(time=10.0, torque=1.2),))
    y, u = close_loop(make_law('pid'), reference, schedule=schedule)
    error = y - reference[:len(y)]
    assert np.max(np.abs(error[1000:1100])) > math.radians(0.2)   # the load pushed
    assert np.max(np.abs(error[-200:])) < math.radians(0.01)
    assert abs(u[-1] - u[900]) > 0.02      # the integral now holds the load


def overshoot_after_saturation(tracking_time_constant: float) -> tuple[float, float]:
    target = math.radians(30.0)
    reference = np.concatenate((np.zeros(10), np.full(1500, target)))
    law = make_law('pid', tracking_time_constant=tracking_time_constant, u_min=4.9,
                   u_max=5.1)
    y, u = close_loop(law, reference, voltage_min=4.9, voltage_max=5.1)
    assert np.mean(u[10:60] == 5.1) > 0.5      # the step saturates the valve
    overshoot = max(0.0, float(np.max(y) - target)) / target
    time_above_band = np.count_nonzero(y > 1.02 * target) * 0.01
    return overshoot, time_above_band


def test_back_calculation_prevents_windup() -> None:
    overshoot, above = overshoot_after_saturation(0.0)        # control_toolbox default Tt
    wound_overshoot, wound_above = overshoot_after_saturation(100.0)   # practically none
    assert overshoot < 0.02 and above == 0.0
    assert wound_overshoot > 0.05 and wound_above > 0.5


def test_derivative_filter_reduces_valve_chatter_from_noise() -> None:
    reference = np.full(1000, math.radians(5.0))
    _, u_filtered = close_loop(make_law('pid', derivative_filter=0.05), reference,
                               noise_std=math.radians(0.05))
    _, u_raw = close_loop(make_law('pid', derivative_filter=0.0), reference,
                          noise_std=math.radians(0.05))
    assert np.std(np.diff(u_filtered[200:])) < 0.5 * np.std(np.diff(u_raw[200:]))


def test_velocity_feedforward_improves_sine_tracking() -> None:
    t = np.arange(1500) * 0.01
    reference = math.radians(20.0) * np.sin(2 * math.pi * 0.5 * t)
    rms = {}
    for gain in (0.0, 0.11):   # 1 / (B(1)/A(1)/Ts) = 0.11 V·s/rad
        y, u = close_loop(make_law('pid', velocity_feedforward=gain), reference)
        rms[gain] = np.sqrt(np.mean((y - reference[:len(y)])[300:] ** 2))
    assert rms[0.11] < 0.5 * rms[0.0]


def test_nonfinite_measurement_holds_the_centre() -> None:
    law = make_law('pid')
    assert law.compute(math.nan, np.zeros(2), None) == 5.0
    assert math.isfinite(law.compute(0.01, np.zeros(2), None))
