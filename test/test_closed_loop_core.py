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

import numpy as np
import pytest

from pam_control.core_loop import (hold, identify_integrator_model, ladder, run_core_loop,
                                   sine, worst_step)
from pam_identify.arx import ArxModel
from pam_sim.disturbances import LoadEvent

run = run_core_loop


@pytest.fixture(scope='module')
def identified() -> ArxModel:
    return identify_integrator_model(seed=0, prbs_seed=100)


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
