"""The linear ARX plant reproduces its difference equation (eq. 8) exactly."""

from __future__ import annotations

import numpy as np
import pytest

from pam_identify.arx import ArxModel
from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.disturbances import DisturbanceSchedule, LoadEvent, ParameterChange
from pam_sim.parameters import ConfigError


def drive(plant, voltages):
    out = [plant.step(v) for v in voltages]
    return (np.array([m.true_position for m in out]), np.array([m.position for m in out]))


def random_input(n, seed=1):
    return 5.0 + np.random.default_rng(seed).uniform(-1.0, 1.0, n)


@pytest.mark.parametrize('a, b, delay, integrator, offset', [
    ((-1.953, 0.9532), (0.00003, 0.00019), 0, False, 0.0),
    ((-1.5, 0.7), (0.02, 0.01), 3, False, 1e-4),
    ((-0.8,), (0.05, -0.02, 0.01), 1, False, 0.0),
    ((-1.2, 0.35), (0.004, 0.002), 2, True, 2e-5),
    ((), (0.1,), 0, False, 0.0),
])
def test_matches_arx_model_simulate_and_hand_loop(a, b, delay, integrator, offset):
    params = ArxPlantParams(a=a, b=b, delay=delay, integrator=integrator, offset=offset)
    voltages = random_input(400)
    y_plant, y_reported = drive(ArxPlant(params), voltages)
    np.testing.assert_array_equal(y_plant, y_reported)         # noise_std = 0
    # The shared model's one-step prediction from the plant's own output is the output itself:
    # ArxModel.predict(u, y)[k] = (1 - A) y + q^-d B u + c at k, with u[k] held over [k, k+1).
    model = ArxModel(a=a, b=b, delay=delay, integrator=integrator, offset=offset)
    u_full = np.append(voltages - 5.0, 0.0)
    y_full = np.concatenate(([0.0], y_plant))
    np.testing.assert_allclose(model.predict(u_full, y_full), y_full, rtol=1e-10, atol=1e-13)
    if offset == 0.0:
        # From rest, the free run of the shared model is the plant: its k-th output is y(k+1).
        np.testing.assert_allclose(y_plant, model.simulate(u_full)[1:], rtol=1e-10, atol=1e-13)
    # The difference equation by hand, in the same order of operations: bit-identical.
    a_full = list(model.full_a_polynomial()[1:])
    u = voltages - 5.0
    y = [0.0] * (len(voltages) + 1)
    for k in range(len(voltages)):
        value = offset
        for j, b_j in enumerate(b):
            i = k - delay - j
            value += b_j * (u[i] if i >= 0 else 0.0)
        for i, a_i in enumerate(a_full):
            value -= a_i * (y[k - i] if k - i >= 0 else 0.0)
        y[k + 1] = value
    np.testing.assert_array_equal(y_plant, np.array(y[1:]))
    assert np.max(np.abs(y_plant)) > 0.0


def test_white_output_noise_is_seeded_and_not_fed_back():
    params = ArxPlantParams(a=(-1.5, 0.7), b=(0.02, 0.01), noise_std=0.01)
    voltages = random_input(2000)
    true_a, noisy_a = drive(ArxPlant(params, seed=3), voltages)
    true_b, noisy_b = drive(ArxPlant(params, seed=3), voltages)
    true_c, noisy_c = drive(ArxPlant(params, seed=4), voltages)
    np.testing.assert_array_equal(noisy_a, noisy_b)
    np.testing.assert_array_equal(true_a, true_c)                # noise does not enter y
    assert not np.array_equal(noisy_a, noisy_c)
    noise = noisy_a - true_a
    assert abs(np.std(noise) - 0.01) < 0.001                     # 2000 samples: ±5 % at 3σ
    assert abs(np.corrcoef(noise[1:], noise[:-1])[0, 1]) < 0.1   # white


def test_saturation_load_and_parameter_change():
    params = ArxPlantParams(a=(-0.9,), b=(0.1,), load_input_gain=0.5)
    schedule = DisturbanceSchedule(loads=(LoadEvent(time=0.5, torque=2.0),),
                                   changes=(ParameterChange(time=1.0, name='b1', value=0.2),))
    plant = ArxPlant(params, schedule)
    out = [plant.step(12.0) for _ in range(150)]
    assert all(m.applied_voltage == 10.0 for m in out)
    # u = 5 V until 0.5 s, 5 - 0.5*2 = 4 V after: DC gain b1/(1 + a1) = 1 rad/V, then 2 rad/V.
    assert out[49].true_position == pytest.approx(5.0 * (1 - 0.9 ** 50), rel=1e-12)
    assert out[99].true_position < out[49].true_position + 1.0
    assert plant.params.b == (0.2,)
    assert out[149].true_position > 7.0      # heading for 2 rad/V * 4 V = 8 rad


@pytest.mark.parametrize('kwargs, message', [
    ({'b': ()}, 'b needs at least one coefficient'),
    ({'delay': -1}, 'delay must be >= 0'),
    ({'sample_time': 0.0}, 'sample_time must be >= 0.0001'),
    ({'noise_std': -1.0}, 'noise_std must be >= 0.0'),
    ({'a': (float('nan'),)}, 'a must be finite'),
    ({'voltage_min': 6.0, 'voltage_max': 4.0}, 'voltage_min must be < voltage_max'),
])
def test_invalid_params_refused(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        ArxPlantParams(**kwargs)


def test_unknown_parameter_change_refused():
    schedule = DisturbanceSchedule(changes=(ParameterChange(1.0, 'a3', 0.1),))
    with pytest.raises(ConfigError, match="cannot change 'a3'"):
        ArxPlant(ArxPlantParams(), schedule)


def test_round_trip_with_the_shared_model():
    model = ArxModel(a=(-1.9, 0.91), b=(0.001, 0.003), delay=2, offset=1e-5)
    assert ArxPlantParams.from_model(model, noise_std=0.001).to_model() == model
