"""
The core loop on the simulated PAM joint, in plain Python: plant → MRLS → GPC (no ROS).

Identification as in ``core_loop.identify_integrator_model``: 40 s PRBS ±0.2 V with 60 ms bits,
least squares of the integrator-constrained 3rd-order model. Then the issue's targets for the
default self-tuning law (adaptive GPC) and the PID baseline in the same run: ladder
0→10→20→30° (overshoot ≤ 2 %, 2 % settling ≤ 0.8 s, steady-state error ≤ 0.05°), sine 20° at
0.5 Hz (RMS ≤ 1°), a 1.2 N·m load step while holding 10° (back within 0.5° in ≤ 0.6 s). Seed 0
of plant noise and PRBS.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core_loop import (CoreRun, hold, identify_integrator_model, ladder,
                                   run_core_loop, sine, worst_step)
from pam_identify.arx import ArxModel
from pam_sim.disturbances import LoadEvent, ParameterChange
from pam_sim.plant import PamJointParams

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


@pytest.fixture(scope='module')
def ladder_runs(identified: ArxModel) -> tuple[CoreRun, CoreRun]:
    """Adaptive GPC and the PID (PidConfig's tuned defaults) on the ladder."""
    return (run('gpc', identified, ladder, 20.0, adaptive=True),
            run('pid', None, ladder, 20.0, adaptive=False))


def test_ladder_targets(ladder_runs: tuple[CoreRun, CoreRun]) -> None:
    gpc, _ = ladder_runs
    overshoot, settling, steady = worst_step(gpc.metrics)
    assert overshoot <= 2.0, gpc.metrics.steps
    assert settling <= 0.8, gpc.metrics.steps
    assert steady <= 0.05, gpc.metrics.steps
    assert not gpc.metrics.diverged and gpc.estimator.diagnostics.resets == 0
    assert np.all(np.isfinite(gpc.estimator.theta))


PID_HOLDS_BETTER = ('the PID tuned by bench/tune_pid.py sits still in one encoder cell during a '
                    'hold (its valve moves 0.002 V rms); GPC, whose answer to one 0.1 deg count '
                    'is 14x the PID\'s, dithers across the quantum: seed 0 gave a steady-state '
                    'error of 0.035 deg (gpc) vs 0.020 deg (pid), both within the 0.05 deg '
                    'target; on the true angle GPC holds the closer (next test)')


@pytest.mark.parametrize('figure', [
    pytest.param(0, id='overshoot'),
    pytest.param(1, id='settling'),
    pytest.param(2, id='steady_state_error',
                 marks=pytest.mark.xfail(reason=PID_HOLDS_BETTER, strict=True)),
])
def test_ladder_better_than_pid(ladder_runs: tuple[CoreRun, CoreRun], figure: int) -> None:
    gpc, pid = ladder_runs
    assert worst_step(gpc.metrics)[figure] < worst_step(pid.metrics)[figure], (
        worst_step(gpc.metrics), worst_step(pid.metrics))


def test_on_the_true_angle_gpc_holds_closer_than_pid(ladder_runs: tuple[CoreRun, CoreRun]
                                                     ) -> None:
    """
    Without the encoder, GPC beats the PID on overshoot and steady-state error too.

    The PID stops where the reading first shows the set-point's count, near the edge of that
    0.1° cell: its reading is right while the joint is ~0.04° off. GPC's dither keeps the
    joint nearer the centre of the cell.
    """
    _, pid = ladder_runs
    (gpc_overshoot, _, gpc_steady), (pid_overshoot, _, pid_steady) = (
        worst_step(r.true_metrics) for r in ladder_runs)
    assert gpc_steady <= 0.05 and gpc_overshoot <= 2.0
    assert gpc_steady < pid_steady and gpc_overshoot < pid_overshoot
    assert pid_steady > worst_step(pid.metrics)[2] + 0.01     # its reading flatters it
    quantum = math.degrees(PamJointParams().encoder_resolution)
    for r in ladder_runs:      # the reading is the true angle within half a count and noise
        assert np.abs(np.degrees(r.angle - r.true_angle)).max() < quantum / 2 + 0.15
        assert not np.array_equal(r.angle, r.true_angle)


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


def test_inertia_doubling_fixed_model_limit_cycles_adaptive_does_not(identified: ArxModel) -> None:
    """Sine, inertia ×2 at 10 s: on the fixed model GPC oscillates on; adapted, it recovers."""
    change = (ParameterChange(10.0, 'inertia', 2.0 * PamJointParams().inertia),)
    adaptive = run('gpc', identified, sine, 20.0, adaptive=True, changes=change)
    fixed = run('gpc', identified, sine, 20.0, adaptive=False, changes=change)
    adapted, frozen = adaptive.metrics.disturbances[0], fixed.metrics.disturbances[0]
    assert frozen.sustained_oscillation and not adapted.sustained_oscillation
    # 2.0 deg at seed 0 (docs/robustness.md: 1.86 median over 20 seeds), the fixed model 12 deg
    assert math.degrees(adapted.final_rms_error) < 3.0
    assert frozen.final_rms_error > 5.0 * adapted.final_rms_error
    assert not adaptive.metrics.diverged
