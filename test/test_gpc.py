"""GPC: exact CARIMA predictions, integral action under load, steps, preview, saturation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from pam_control.carima import CarimaPredictor
from pam_control.gpc import GpcConfig
from pam_control.laws import make_law
from pam_identify.arx import ArxModel
from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.disturbances import DisturbanceSchedule, LoadEvent
from pam_sim.parameters import ConfigError

# An integrator-constrained 3rd-order model like the one identified on the PAM joint (rad, V).
PAM_LIKE = ArxModel(a=(-0.986, -0.473, 0.521), b=(0.0023, 0.0013, 0.00186), delay=1,
                    integrator=True)
STABLE = ArxModel(a=(-1.5, 0.7), b=(0.05, 0.03))


def close_loop(law, model: ArxModel, reference: np.ndarray, horizon: int = 20,
               schedule: DisturbanceSchedule | None = None, plant_model: ArxModel | None = None,
               **plant_overrides: float):
    plant_params = ArxPlantParams.from_model(plant_model or model, **plant_overrides)
    plant = ArxPlant(plant_params, schedule=schedule)
    measurement = plant.reset()
    n = len(reference) - horizon - 1
    y, u = np.zeros(n), np.zeros(n)
    for k in range(n):
        y[k] = measurement.position
        u[k] = law.compute(y[k], reference[k:k + horizon + 1], model)
        measurement = plant.step(u[k])
    return y, u


@pytest.mark.parametrize('model', [PAM_LIKE, STABLE, ArxModel(a=(-0.5,), b=(0.3,), delay=3)],
                         ids=['pam_like', 'stable', 'delay3'])
@pytest.mark.parametrize('observer', [(), (-0.8,), (-1.2, 0.36)], ids=['T1', 'T08', 'T2'])
def test_predictor_is_exact_on_noise_free_data(model: ArxModel, observer: tuple) -> None:
    """Free response + G·Δu equals the model's own future output (any T: no noise)."""
    rng = np.random.default_rng(0)
    horizon = 15
    t_poly = np.array([1.0, *observer])
    predictor = CarimaPredictor(model, t_poly, horizon)
    n_past, n_future = 60, horizon + 1
    u = np.concatenate((rng.normal(0, 1, n_past), np.full(n_future, 0.0)))
    move = 0.7                                  # Δu(t) = move, then held (Nu = 1)
    t = n_past
    u[t:] = u[t - 1] + move
    y = model.simulate(u)
    # filtered signals up to t (y) and t-1 (Δu)
    du = np.diff(u, prepend=0.0)
    y_f = np.zeros(t + 1)
    du_f = np.zeros(t)
    for k in range(t + 1):
        y_f[k] = y[k] - sum(ti * y_f[k - 1 - i] for i, ti in enumerate(observer) if k - 1 - i >= 0)
    for k in range(t):
        du_f[k] = du[k] - sum(ti * du_f[k - 1 - i] for i, ti in enumerate(observer)
                              if k - 1 - i >= 0)
    state = np.concatenate((y_f[t::-1][:predictor.n_y], du_f[t - 1::-1][:predictor.n_u]))
    predicted = predictor.free_map @ state + predictor.step_response * move
    np.testing.assert_allclose(predicted, y[t + 1:t + 1 + horizon], rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize('model', [PAM_LIKE, STABLE], ids=['pam_like', 'stable'])
def test_zero_steady_state_error_under_constant_load(model: ArxModel) -> None:
    """Integral action from CARIMA's Δ: a load (input) and an offset (output) are rejected."""
    reference = np.full(1500, math.radians(10.0))
    schedule = DisturbanceSchedule(loads=(LoadEvent(time=5.0, torque=1.2),))
    law = make_law('gpc')
    y, u = close_loop(law, model, reference, schedule=schedule,
                      plant_model=replace(model, offset=0.0005))
    error = y - reference[:len(y)]
    assert np.max(np.abs(error[-100:])) < 1e-6
    assert np.max(np.abs(error[480:520])) > math.radians(0.1)   # the load did push the joint
    assert np.all((u >= 0.0) & (u <= 10.0))


def test_step_without_overshoot_and_settling() -> None:
    target = math.radians(10.0)
    reference = np.concatenate((np.zeros(50), np.full(400, target)))
    y, u = close_loop(make_law('gpc'), PAM_LIKE, reference)
    after = y[50:]
    overshoot = max(0.0, float(np.max(after) - target)) / target
    assert overshoot < 0.02
    outside = np.flatnonzero(np.abs(after - target) > 0.02 * target)
    settling = (outside[-1] + 1) * 0.01
    assert settling < 0.8
    assert np.all(np.abs(y[:50]) < 1e-12)      # a step is not anticipated from the preview


def settling_time(y: np.ndarray, target: float) -> float:
    """2 % settling time [s] of ``y`` sampled at 10 ms from the step on."""
    outside = np.flatnonzero(np.abs(y - target) > 0.02 * abs(target))
    return (outside[-1] + 1) * 0.01 if outside.size else 0.0


def test_step_shaping_keeps_the_step_fast_with_a_slow_feedback_alpha() -> None:
    """The shaped step (prefilter β) is taken in < 0.8 s; the same slow α alone takes > 0.8 s."""
    target = math.radians(10.0)
    reference = np.concatenate((np.zeros(50), np.full(400, target)))
    y_shaped, _ = close_loop(make_law('gpc'), PAM_LIKE, reference)
    y_alpha, _ = close_loop(make_law('gpc', step_shaping=0.0), PAM_LIKE, reference)
    assert GpcConfig().step_shaping > 0.0
    assert settling_time(y_shaped[50:], target) < 0.8 < settling_time(y_alpha[50:], target)
    assert np.max(y_shaped) - target < 1e-3 * target
    assert np.all(np.abs(y_shaped[:50]) < 1e-12)      # the shaped step is not anticipated either
    with pytest.raises(ConfigError, match='step_shaping'):
        GpcConfig(step_shaping=1.0)


def test_preview_tracks_a_sine_ahead_of_time() -> None:
    t = np.arange(1200) * 0.01
    reference = math.radians(20.0) * np.sin(2 * math.pi * 0.5 * t)
    y_preview, _ = close_loop(make_law('gpc'), PAM_LIKE, reference)
    y_blind, _ = close_loop(make_law('gpc', step_threshold=0.0), PAM_LIKE, reference)
    window = slice(200, len(y_preview))
    rms_preview = np.sqrt(np.mean((y_preview - reference[:len(y_preview)])[window] ** 2))
    rms_blind = np.sqrt(np.mean((y_blind - reference[:len(y_blind)])[window] ** 2))
    assert rms_preview < 0.1 * rms_blind
    assert rms_preview < math.radians(1.0)


def test_saturation_without_windup() -> None:
    """A 40° step rails a ±0.1 V valve; the applied u in the prediction prevents overshoot."""
    target = math.radians(40.0)
    reference = np.concatenate((np.zeros(20), np.full(600, target)))
    law = make_law('gpc', u_min=4.9, u_max=5.1)
    y, u = close_loop(law, PAM_LIKE, reference, voltage_min=4.9, voltage_max=5.1)
    assert np.mean(u[20:120] == 5.1) > 0.5
    assert np.all((u >= 4.9) & (u <= 5.1))
    overshoot = max(0.0, float(np.max(y) - target)) / target
    assert overshoot < 0.05
    assert abs(y[-1] - target) < 1e-4


def test_model_change_rebuilds_the_predictor_and_nu_above_one() -> None:
    reference = np.full(800, 0.1)
    law = make_law('gpc', control_horizon=3, horizon=25)
    y, _ = close_loop(law, STABLE, reference)
    assert abs(y[-1] - 0.1) < 1e-6
    y2, _ = close_loop(law, PAM_LIKE, reference)
    assert abs(y2[-1] - 0.1) < 1e-6


def test_hold_without_model_and_config_errors() -> None:
    law = make_law('gpc')
    assert law.compute(0.2, np.zeros(21), None) == 5.0
    assert not law.diagnostics.model_ready
    with pytest.raises(ConfigError, match='prediction_start'):
        GpcConfig(prediction_start=30, horizon=20)
    with pytest.raises(ConfigError, match='observer'):
        GpcConfig(observer=(-1.5,))
    with pytest.raises(ConfigError, match='control_horizon'):
        GpcConfig(control_horizon=25, horizon=20)
    with pytest.raises(ConfigError, match='unknown'):
        make_law('gpc', horizn=20)


@pytest.mark.parametrize('model', [PAM_LIKE, STABLE], ids=['pam_like', 'stable'])
def test_two_move_gain_is_the_least_squares_solution(model: ArxModel) -> None:
    """Nu = 2 (the default) in closed form = first row of (GᵀG + λI)⁻¹Gᵀ (CMT 1987, eq. 10)."""
    law = make_law('gpc')
    law.compute(0.0, np.zeros(51), model)
    c = law.config
    assert c.control_horizon == 2
    predictor = CarimaPredictor(model.in_unit('rad'), np.asarray(law._observer), c.horizon)
    g = predictor.step_response
    n1 = c.prediction_start
    big_g = np.column_stack([np.concatenate((np.zeros(j), g))[:c.horizon] for j in range(2)])
    big_g = big_g[n1 - 1:]
    first_row = np.linalg.solve(big_g.T @ big_g + law._lambda * np.eye(2), big_g.T)[0]
    np.testing.assert_allclose(law._gain_sum, first_row.sum(), rtol=1e-10)
    np.testing.assert_allclose(law._gain_free, first_row @ predictor.free_map[n1 - 1:],
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('name', ['gpc', 'mvc', 'pid'])
def test_prepare_ahead_changes_nothing_but_when(name: str) -> None:
    """``prepare(model)`` on arrival, then ``compute``: the same voltages as computing alone."""
    rng = np.random.default_rng(3)
    models = [replace(PAM_LIKE, a=tuple(np.array(PAM_LIKE.a) + 1e-3 * rng.standard_normal(3)))
              for _ in range(40)]
    ahead, alone = make_law(name), make_law(name)
    reference = np.full(51, 0.1)
    for k, model in enumerate(models):
        y = 0.001 * k
        ahead.prepare(model)
        assert ahead.compute(y, reference, model) == alone.compute(y, reference, model)


def test_a_missing_reading_keeps_the_move_history_aligned() -> None:
    """With T = 1 the filtered Δu history is the applied moves, a NaN sample included."""
    law = make_law('gpc', observer=())
    reference = np.full(21, 0.2)
    outputs = [law.compute(y, reference, PAM_LIKE) for y in (0.0, 0.01, 0.03)]
    outputs.append(law.compute(math.nan, reference, PAM_LIKE))    # held: the last output
    outputs.append(law.compute(0.06, reference, PAM_LIKE))
    assert outputs[3] == outputs[2]
    moves = np.diff(outputs)[::-1]        # newest first; the newest enters at the next sample
    assert len(law._du_f) == 3 and moves[2] != 0.0      # the move before the missing one
    np.testing.assert_allclose(law._du_f, moves[1:4], atol=1e-12)


def test_a_model_without_gain_and_no_move_weight_is_refused() -> None:
    """λ = 0 and B = 0: (GᵀG + λI) is singular; the law says so instead of a NaN turned 5 V."""
    law = make_law('gpc', move_weight=0.0)
    dead = ArxModel(a=(-0.5,), b=(0.0,))
    with np.errstate(divide='ignore', invalid='ignore'), \
            pytest.raises(ArithmeticError, match='not finite'):
        law.compute(0.0, np.zeros(31), dead)
