"""PID baseline: integral action, back-calculation anti-windup, derivative filter, feed-forward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.laws import make_law
from pam_identify.arx import ArxModel
from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.disturbances import DisturbanceSchedule, LoadEvent
from pam_sim.plant import PamJointParams, PamJointPlant

PAM_LIKE = ArxModel(a=(-0.986, -0.473, 0.521), b=(0.0023, 0.0013, 0.00186), delay=1,
                    integrator=True)
STEP = math.radians(10.0)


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


DESIGN_GAINS = {'kp': math.degrees(0.015), 'ki': math.degrees(0.005), 'kd': math.degrees(0.0005),
                'derivative_filter': 0.02, 'velocity_feedforward': 0.0,
                'derivative_on_measurement': False}


def pam_joint_step(law, seconds: float = 3.0) -> np.ndarray:
    """Run the simulated joint (seed 0) from rest to a 10° step at 0.5 s [rad], 0.3 s of CPU."""
    plant = PamJointPlant(PamJointParams(), seed=0)
    measurement = plant.reset()
    n = int(round(seconds / plant.sample_time))
    y = np.zeros(n)
    for k in range(n):
        y[k] = measurement.true_position
        reference = STEP * (plant.time + plant.sample_time * np.arange(2) >= 0.5)
        measurement = plant.step(law.compute(measurement.position, reference, None))
    return y[50:]


def test_default_tuning_settles_a_step_on_the_pam_joint() -> None:
    """
    The tuned PID gains beside the DESIGN gains on the simulated joint.

    PidConfig's tuned gains: ≤ 2 % overshoot and within 2 % after 1.5 s; DESIGN's gains in
    rad on the same plant ring past 10 % (the loop gain they give here is about 1.5× the
    prototype's), which is why the defaults were retuned (bench/tune_pid.py).
    """
    tuned = pam_joint_step(make_law('pid'))
    assert np.max(tuned) <= 1.02 * STEP
    assert np.all(np.abs(tuned[150:] - STEP) <= 0.02 * STEP)
    design = pam_joint_step(make_law('pid', **DESIGN_GAINS))
    assert np.max(design) > 1.1 * STEP


def test_feedforward_skips_reference_steps() -> None:
    """A step is no velocity: kff·Δr/Ts would be a one-sample impulse (1.9 V for 10° here)."""
    with_ff = make_law('pid', velocity_feedforward=0.19)
    without = make_law('pid', velocity_feedforward=0.0)
    step = np.array([0.0, STEP])
    assert with_ff.compute(0.0, step, None) == pytest.approx(without.compute(0.0, step, None))
    ramp = np.array([0.0, 0.005])
    with_ff.reset()
    without.reset()
    assert with_ff.compute(0.0, ramp, None) - without.compute(0.0, ramp, None) == \
        pytest.approx(0.19 * 0.005 / 0.01)


def test_derivative_on_measurement_has_no_kick_at_a_step() -> None:
    """On the error a step kicks kd·Δr/(Tf + Ts); on the measurement only kp·e acts."""
    for on_measurement, kick in ((True, 0.0), (False, 0.075 * STEP / (0.014 + 0.01))):
        law = make_law('pid', derivative_on_measurement=on_measurement, kd=0.075,
                       derivative_filter=0.014, velocity_feedforward=0.0)
        law.compute(0.0, np.zeros(2), None)
        u = law.compute(0.0, np.full(2, STEP), None)
        assert u - 5.0 == pytest.approx(law.config.kp * STEP + kick, rel=0.02)


def test_zero_steady_state_error_under_constant_load() -> None:
    reference = np.full(4000, math.radians(10.0))      # the integral settles in τ ≈ 4 s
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


def test_no_integral_means_nothing_to_unwind() -> None:
    """With ki = 0 and a tracking time constant: saturation must not build a hidden integral."""
    law = make_law('pid', kp=100.0, ki=0.0, kd=0.0, velocity_feedforward=0.0,
                   tracking_time_constant=0.1)
    for _ in range(200):                            # far from the set-point: 10 V rail
        assert law.compute(0.0, np.full(2, 1.0), None) == 10.0
    assert law.compute(0.0, np.zeros(2), None) == pytest.approx(5.0)   # P-only at zero error


def test_derivative_skips_a_missing_sample() -> None:
    """After a NaN, the next derivative is not the change over two periods divided by one."""
    law = make_law('pid', kp=0.0, ki=0.0, kd=1.0, derivative_filter=0.0,
                   velocity_feedforward=0.0)
    law.compute(0.0, np.zeros(2), None)
    law.compute(math.nan, np.zeros(2), None)
    assert law.compute(0.01, np.zeros(2), None) == pytest.approx(5.0)   # no derivative yet
    assert law.compute(0.02, np.zeros(2), None) == pytest.approx(5.0 - 1.0)   # -kd Δy / Ts
