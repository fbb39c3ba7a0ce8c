"""The shared ArxModel against its defining difference equation (eqs. 5, 8) and its algebra."""

from __future__ import annotations

import numpy as np
import pytest

from pam_identify.arx import ArxModel, ModelError


def difference_equation(model: ArxModel, u: np.ndarray, y_initial: np.ndarray | None = None
                        ) -> np.ndarray:
    """
    Run ``w(k) = -Σ a_i w(k-i) + Σ b_j u(k-d-j) + c`` as a plain loop.

    ``w = Δy`` when integrating; the model starts at rest unless ``y_initial`` is given.
    """
    n = len(u)
    y = np.zeros(n)
    order = model.na + (1 if model.integrator else 0)
    first = 0
    if y_initial is not None:
        y[:order] = y_initial
        first = order
    for k in range(first, n):
        def w(j: int) -> float:
            if model.integrator:
                return (y[j] if j >= 0 else 0.0) - (y[j - 1] if j >= 1 else 0.0)
            return y[j] if j >= 0 else 0.0
        value = model.offset
        value -= sum(model.a[i] * w(k - 1 - i) for i in range(model.na))
        value += sum(model.b[j] * u[k - model.delay - 1 - j]
                     for j in range(model.nb) if k - model.delay - 1 - j >= 0)
        y[k] = value + (y[k - 1] if model.integrator and k >= 1 else 0.0)
    return y


MODELS = [
    ArxModel(a=(-1.9115, 0.91264), b=(-0.002212, 0.05933), delay=1),
    ArxModel(a=(-1.2, 0.5, -0.1), b=(0.3, -0.2, 0.05), delay=3, offset=0.02),
    ArxModel(a=(-0.6,), b=(0.1, 0.2), delay=0, integrator=True, offset=-0.01),
    ArxModel(a=(-1.5, 0.7, -0.12), b=(0.01, 0.02, 0.005), delay=2, integrator=True,
             offset=0.001),
]


@pytest.mark.parametrize('model', MODELS)
def test_simulate_is_the_difference_equation(model: ArxModel) -> None:
    u = np.random.default_rng(3).normal(size=120)
    np.testing.assert_allclose(model.simulate(u), difference_equation(model, u),
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('model', MODELS)
def test_simulate_from_initial_outputs(model: ArxModel) -> None:
    u = np.random.default_rng(4).normal(size=80)
    order = model.na + (1 if model.integrator else 0)
    y0 = np.linspace(0.3, -0.2, order)
    simulated = model.simulate(u, y_initial=y0)
    np.testing.assert_allclose(simulated[:order], y0)
    np.testing.assert_allclose(simulated, difference_equation(model, u, y0), rtol=1e-9,
                               atol=1e-12)
    with pytest.raises(ModelError, match='y_initial'):
        model.simulate(u, y_initial=np.zeros(order + 1))


@pytest.mark.parametrize('model', MODELS)
def test_predict_is_one_step_ahead(model: ArxModel) -> None:
    rng = np.random.default_rng(5)
    u = rng.normal(size=60)
    y = model.simulate(u) + rng.normal(scale=0.1, size=60)
    w = np.diff(y, prepend=0.0) if model.integrator else y
    predicted = model.predict(u, y)
    start = max(model.na + (1 if model.integrator else 0), model.delay + model.nb)
    for k in range(start, 60):
        step = (model.offset - sum(model.a[i] * w[k - 1 - i] for i in range(model.na))
                + sum(model.b[j] * u[k - model.delay - 1 - j] for j in range(model.nb)))
        expected = step + (y[k - 1] if model.integrator else 0.0)
        assert predicted[k] == pytest.approx(expected, abs=1e-10)
    with pytest.raises(ModelError, match='same shape'):
        model.predict(u, y[:-1])


@pytest.mark.parametrize('model', MODELS)
def test_frequency_response_is_b_over_a_on_the_unit_circle(model: ArxModel) -> None:
    frequencies = np.array([0.1, 1.0, 7.5, 30.0])
    z = np.exp(2j * np.pi * frequencies * model.sample_time)
    a = model.full_a_polynomial()
    numerator = z ** -(model.delay + 1) * np.polyval(np.array(model.b)[::-1], 1 / z)
    denominator = np.polyval(a[::-1], 1 / z)
    np.testing.assert_allclose(model.frequency_response(frequencies),
                               numerator / denominator, rtol=1e-9)


def test_dc_gain_and_static_response() -> None:
    model = MODELS[0]
    gain = sum(model.b) / (1 + sum(model.a))
    assert model.dc_gain() == pytest.approx(gain)
    assert model.frequency_response(np.array([0.0]))[0].real == pytest.approx(gain)
    step = model.simulate(np.ones(3000))
    assert step[-1] == pytest.approx(gain, rel=1e-6)
    assert MODELS[2].dc_gain() == float('inf')


def test_poles_and_zeros() -> None:
    model = MODELS[0]
    poles = np.sort(model.poles())
    assert np.allclose(np.sort(np.roots([1.0, *model.a])), poles)
    assert np.all(np.abs(poles) < 1)
    np.testing.assert_allclose(model.zeros(), [-model.b[1] / model.b[0]])
    integrator_poles = MODELS[2].poles()
    assert np.min(np.abs(integrator_poles - 1.0)) < 1e-12
    assert np.min(np.abs(integrator_poles - 0.6)) < 1e-12
    assert ArxModel(a=(0.5,), b=(1.0,)).zeros().size == 0


def test_integrator_form_is_a_times_delta() -> None:
    model = MODELS[2]
    np.testing.assert_allclose(model.full_a_polynomial(), [1.0, -1.6, 0.6])
    u = np.random.default_rng(6).normal(size=50)
    y = model.simulate(u)
    velocity_model = ArxModel(a=model.a, b=model.b, delay=model.delay, offset=model.offset)
    np.testing.assert_allclose(np.diff(y, prepend=0.0), velocity_model.simulate(u),
                               atol=1e-12)


def test_unit_conversion() -> None:
    model = ArxModel(a=(-1.5, 0.6), b=(0.2, 0.1), delay=1, offset=0.01,
                     covariance=np.diag([1e-4, 1e-4, 1e-6, 1e-6, 1e-8]))
    degrees = model.in_unit('deg')
    assert degrees.output_unit == 'deg'
    assert degrees.a == model.a
    np.testing.assert_allclose(degrees.b, np.degrees(model.b))
    assert degrees.offset == pytest.approx(np.degrees(0.01))
    np.testing.assert_allclose(np.diag(degrees.covariance)[:2], [1e-4, 1e-4])
    np.testing.assert_allclose(np.diag(degrees.covariance)[2:],
                               np.array([1e-6, 1e-6, 1e-8]) * np.degrees(1.0) ** 2)
    u = np.random.default_rng(7).normal(size=40)
    np.testing.assert_allclose(degrees.simulate(u), np.degrees(model.simulate(u)))
    back = degrees.in_unit('rad')
    np.testing.assert_allclose(back.b, model.b)
    np.testing.assert_allclose(back.covariance, model.covariance)
    assert model.in_unit('rad') is model


def test_parameter_vector_round_trip_and_errors() -> None:
    model = MODELS[1]
    theta = model.parameter_vector(with_offset=True)
    assert model.parameter_names(with_offset=True) == ['a1', 'a2', 'a3', 'b1', 'b2', 'b3', 'c']
    assert model.with_parameters(theta, with_offset=True) == model
    with pytest.raises(ModelError, match='shape'):
        model.with_parameters(theta[:-2])
    with pytest.raises(ModelError, match='delay'):
        ArxModel(a=(0.1,), b=(1.0,), delay=-1)
    with pytest.raises(ModelError, match='finite'):
        ArxModel(a=(float('nan'),), b=(1.0,))
    with pytest.raises(ModelError, match='b coefficient'):
        ArxModel(a=(0.1,), b=())
