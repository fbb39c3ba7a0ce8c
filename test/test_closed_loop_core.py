"""
The core loop on the simulated PAM joint, in plain Python: plant → MRLS → GPC (no ROS).

Identification as in DESIGN.md: 20 s PRBS ±0.2 V with 50 ms bits, least squares of the
integrator-constrained 3rd-order model. Then the issue's targets for the default self-tuning law
(adaptive GPC) and the PID baseline in the same run: ladder 0→10→20→30° (overshoot ≤ 2 %, 2 %
settling ≤ 0.8 s, steady-state error ≤ 0.05°), sine 20° at 0.5 Hz (RMS ≤ 1°), a 1.2 N·m load
step while holding 10° (back within 0.5° in ≤ 0.6 s). Seed 0 of plant noise and PRBS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from pam_control.laws import make_law
from pam_control.metrics import TrackingMetrics, evaluate
from pam_control.mrls import MrlsConfig, MrlsEstimator
from pam_identify.arx import ArxModel
from pam_identify.least_squares import fit_least_squares_auto_delay
from pam_identify.objective import ModelStructure
from pam_sim.disturbances import DisturbanceSchedule, LoadEvent
from pam_sim.plant import PamJointParams, PamJointPlant

PREVIEW = 30          # samples of future reference given to the law
LADDER_STEPS = (5.0, 10.0, 15.0)


def ladder(t: np.ndarray) -> np.ndarray:
    return math.radians(10.0) * sum((t >= s).astype(float) for s in LADDER_STEPS)


def sine(t: np.ndarray) -> np.ndarray:
    return math.radians(20.0) * np.sin(2 * math.pi * 0.5 * t)


def hold(t: np.ndarray) -> np.ndarray:
    return np.full_like(t, math.radians(10.0))


@dataclass
class Run:
    metrics: TrackingMetrics
    estimator: MrlsEstimator | None
    voltage: np.ndarray


@pytest.fixture(scope='module')
def identified() -> ArxModel:
    params = PamJointParams()
    plant = PamJointPlant(params, seed=0)
    rng = np.random.default_rng(100)
    n = int(20.0 / params.sample_time)
    u = np.repeat(rng.choice([-0.2, 0.2], n // 5 + 1), 5)[:n]     # 50 ms bits
    y = np.zeros(n)
    y[0] = plant.reset().position
    for k in range(n - 1):
        y[k + 1] = plant.step(5.0 + u[k]).position
    structure = ModelStructure(na=3, nb=3, integrator=True)
    return fit_least_squares_auto_delay(u, y, structure, max_delay=3).model


def run(law_name: str, model: ArxModel | None, reference: Callable[[np.ndarray], np.ndarray],
        duration: float, adaptive: bool, load: LoadEvent | None = None) -> Run:
    params = PamJointParams()
    schedule = DisturbanceSchedule(loads=(load,)) if load else None
    plant = PamJointPlant(params, schedule=schedule, seed=0)
    law = make_law(law_name)
    estimator = MrlsEstimator(model, MrlsConfig()) if adaptive else None
    ts = params.sample_time
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    y, r, u = np.zeros(n), reference(t), np.zeros(n)
    measurement = plant.reset()
    applied = 5.0
    for k in range(n):
        if estimator is not None and k:
            estimator.update(measurement.position, applied)
        current = estimator.model if estimator is not None else model
        y[k] = measurement.position
        u[k] = law.compute(y[k], reference(t[k] + ts * np.arange(PREVIEW + 1)), current)
        measurement = plant.step(u[k])
        applied = measurement.applied_voltage
    disturbances = ((load.time, 'load'),) if load else ()
    steps = LADDER_STEPS if reference is ladder else ()
    metrics = evaluate(t, r, y, u, step_times=steps, disturbances=disturbances)
    return Run(metrics, estimator, u)


def worst_step(metrics: TrackingMetrics) -> tuple[float, float, float]:
    """Worst overshoot [%], settling [s] (inf: never) and steady-state error [deg]."""
    return (max(s.overshoot_percent for s in metrics.steps),
            max(s.settling_time if s.settling_time is not None else math.inf
                for s in metrics.steps),
            math.degrees(max(s.steady_state_error for s in metrics.steps)))


def test_identified_model_has_the_plant_gain(identified: ArxModel) -> None:
    """DESIGN: ≈150–500 deg/s per volt near the centre; ≈ 262 deg/V at -97° at 0.25 Hz."""
    assert identified.integrator and identified.na == 3 and sum(identified.b) > 0
    response = identified.frequency_response(np.array([0.25]))[0]
    assert 150.0 < math.degrees(abs(response)) < 500.0
    assert -120.0 < math.degrees(np.angle(response)) < -80.0


def test_ladder_targets_and_better_than_pid(identified: ArxModel) -> None:
    gpc = run('gpc', identified, ladder, 20.0, adaptive=True)
    pid = run('pid', None, ladder, 20.0, adaptive=False)
    overshoot, settling, steady = worst_step(gpc.metrics)
    assert overshoot <= 2.0, gpc.metrics.steps
    assert settling <= 0.8, gpc.metrics.steps
    assert steady <= 0.05, gpc.metrics.steps
    pid_overshoot, pid_settling, pid_steady = worst_step(pid.metrics)
    assert overshoot < pid_overshoot and settling < pid_settling and steady < pid_steady
    assert not gpc.metrics.diverged and gpc.estimator.diagnostics.resets == 0
    assert np.all(np.isfinite(gpc.estimator.theta))


def test_sine_target_and_better_than_pid(identified: ArxModel) -> None:
    gpc = run('gpc', identified, sine, 20.0, adaptive=True)
    pid = run('pid', None, sine, 20.0, adaptive=False)
    assert math.degrees(gpc.metrics.rms_error) <= 1.0
    assert gpc.metrics.rms_error < 0.5 * pid.metrics.rms_error
    assert not gpc.metrics.diverged


def test_load_step_recovery_and_better_than_pid(identified: ArxModel) -> None:
    load = LoadEvent(time=5.0, torque=1.2)
    gpc = run('gpc', identified, hold, 10.0, adaptive=True, load=load)
    pid = run('pid', None, hold, 10.0, adaptive=False, load=load)
    event = gpc.metrics.disturbances[0]
    assert event.recovery_time is not None and event.recovery_time <= 0.6
    assert math.degrees(event.band) == pytest.approx(0.5)
    pid_event = pid.metrics.disturbances[0]
    assert event.peak_error < pid_event.peak_error
    assert pid_event.recovery_time is None or event.recovery_time < pid_event.recovery_time
